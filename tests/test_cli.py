"""The command line: info, physics, render, export-character, and its errors."""
import json
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from conftest import MOCAP, needs_mocap
from sketchmotion.cli import main
from sketchmotion.io.bvh import load_bvh


def run(args, capsys):
    rc = main(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_info_preset_json(capsys):
    rc, out, _ = run(["info", "adult-male", "--json"], capsys)
    info = json.loads(out)
    assert rc == 0 and info["character"]["dofs"] == 51 and info["character"]["total_mass_kg"] == 73.0


@needs_mocap
def test_info_bvh(capsys):
    rc, out, _ = run(["info", str(MOCAP / "bandai1_run_normal_001.bvh"), "--json"], capsys)
    info = json.loads(out)
    assert rc == 0 and info["frames"] == 24 and info["fps"] == 30.0
    assert info["import"]["units"] == "cm" and info["import"]["merged_root"] == "joint_Root"
    rc, out, _ = run(["info", str(MOCAP / "bandai1_run_normal_001.bvh")], capsys)
    assert "24 at 30 fps" in out and "merged" in out


@needs_mocap
def test_physics_json_matches_api(capsys, tmp_path):
    path = MOCAP / "sfu_0005_JumpRope001.bvh"
    plot = tmp_path / "p.png"
    rc, out, err = run(["physics", str(path), "--json", "--plot", str(plot)], capsys)
    doc = json.loads(out)
    T = doc["frames"]
    for key in ("com", "linear_momentum", "angular_momentum"):
        assert np.asarray(doc[key]).shape == (T, 3)
    ref = load_bvh(path).motion.physics()
    np.testing.assert_allclose(doc["angular_momentum"], ref["angular_momentum"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(doc["linear_momentum"]) / doc["total_mass_kg"], ref["com_velocity"],
                               atol=1e-9)
    assert plot.stat().st_size > 10_000


def test_physics_csv_with_preset_character(capsys, tmp_path, monkeypatch):
    """A table written to a file gets its plot beside it, not in the working directory."""
    from sketchmotion import Motion, preset
    from sketchmotion.io.bvh import write_bvh
    ch = preset("child")
    q = np.tile(ch.default_q(), (5, 1))
    q[:, ch.dof_index("l_shank:rx")] = np.linspace(0, 1, 5)
    write_bvh(Motion(ch, q, 25.0), tmp_path / "c.bvh")
    (tmp_path / "out").mkdir()
    out_csv = tmp_path / "out" / "c.csv"
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")
    rc, _, _ = run(["physics", str(tmp_path / "c.bvh"), "--character", "child", "-o", str(out_csv)], capsys)
    assert (tmp_path / "out" / "c_physics.png").stat().st_size > 10_000 and not any((tmp_path / "cwd").iterdir())
    rows = out_csv.read_text().strip().splitlines()
    assert rc == 0 and rows[0].startswith("frame,time_s,com_x") and len(rows) == 6
    vals = np.array([r.split(",") for r in rows[1:]], float)
    ref = Motion(ch, q, 25.0).physics()
    np.testing.assert_allclose(vals[:, 2:5], ref["com"], atol=1e-8)


def test_export_mjcf_loads_in_mujoco(capsys, tmp_path):
    out = tmp_path / "tl.xml"
    rc, _, _ = run(["export-character", "three-legged", "--format", "mjcf", "-o", str(out)], capsys)
    model = mujoco.MjModel.from_xml_path(str(out))
    assert rc == 0 and model.nq == 58 and model.body_subtreemass[0] == pytest.approx(73.0)
    rc, out_json, _ = run(["export-character", "child", "--format", "json"], capsys)
    assert json.loads(out_json)["name"] == "child"


@needs_mocap
def test_export_bvh_character_json(capsys, tmp_path):
    rc, _, _ = run(["export-character", str(MOCAP / "cmu_01_01_forward_jumps.bvh"), "--format", "json",
                    "-o", str(tmp_path / "cmu.json")], capsys)
    rc2, out, _ = run(["info", str(tmp_path / "cmu.json"), "--json"], capsys)
    assert rc == rc2 == 0 and json.loads(out)["character"]["bodies"] == 31


@needs_mocap
def test_render_gif(capsys, tmp_path):
    out = tmp_path / "r.gif"
    rc, _, err = run(["render", str(MOCAP / "bandai1_dash_normal_001.bvh"), "-o", str(out), "--every", "5",
                      "--width", "160", "--height", "120", "--quiet"], capsys)
    import imageio.v3 as iio
    assert rc == 0 and iio.imread(out, index=None).shape[0] == 4


def test_errors_are_messages_not_tracebacks(capsys, tmp_path):
    rc, _, err = run(["info", "dragon"], capsys)
    assert rc == 2 and "neither a preset" in err
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT a\n{\n OFFSET 0 0\n}\n")
    rc, _, err = run(["physics", str(bad)], capsys)
    assert rc == 2 and "line 5" in err and "bad.bvh" in err
    rc, _, err = run(["render", str(bad), "-o", str(tmp_path / "x.mp4")], capsys)
    assert rc == 2
    # an output the video writer cannot take is refused before any frame is rendered (an mp4 in
    # a missing folder was ffmpeg's traceback after the rendering; a folder, after it too)
    good = tmp_path / "still.bvh"
    from sketchmotion import Motion, preset
    from sketchmotion.io.bvh import write_bvh
    write_bvh(Motion(preset("child"), np.tile(preset("child").default_q(), (3, 1)), 30.0), good)
    for target, msg in ((tmp_path / "no" / "x.mp4", "does not exist"), (tmp_path, "unknown image/video format")):
        rc, _, err = run(["render", str(good), "-o", str(target)], capsys)
        assert rc == 2 and msg in err and "frame/s" not in err and "Traceback" not in err   # no frame rendered
    rc, _, err = run(["render", str(good), "-o", str(tmp_path / "x.gif"), "--frames", "2:1"], capsys)
    assert rc == 2 and "need 0 <= START < STOP <= 3" in err


def test_motion_commands_take_a_sketch_or_an_example(capsys, tmp_path):
    """detect, physics and render read a sketch (file or example name) as its interpolated
    motion (they parsed the JSON as a BVH: "no MOTION section"); --character retargets it."""
    from sketchmotion import load_sketch
    from sketchmotion.examples import example_path
    rc, out, _ = run(["detect", "broad-jump", "--ground", "0", "--json", str(tmp_path / "d.json")], capsys)
    stages = [(s["kind"], s["first"], s["last"]) for s in json.loads((tmp_path / "d.json").read_text())["stages"]]
    assert rc == 0 and stages == [("ground", 0, 25), ("flight", 26, 40), ("ground", 41, 59)]
    rc, out, _ = run(["physics", str(example_path("twist-jumps")), "--json", "--no-plot"], capsys)
    ref = load_sketch(example_path("twist-jumps")).interpolate().physics()
    assert rc == 0 and np.allclose(json.loads(out)["com"], ref["com"], atol=1e-12)
    gif = tmp_path / "child.gif"
    rc, _, _ = run(["render", "broad-jump", "-o", str(gif), "--frames", "0:2", "--character", "child",
                    "--width", "160", "--height", "120", "--quiet"], capsys)
    assert rc == 0 and gif.stat().st_size > 1000
    rc, _, err = run(["detect", "broad-jump", "--scale", "2"], capsys)
    assert rc == 2 and "--scale applies to BVH files" in err
    # a sketch's flight falls as drawn (played at half speed: a quarter of its -9.0); synthesis makes
    # it g, so no warning, where a captured clip's would get one
    slow = json.loads(example_path("broad-jump").read_text()) | {"fps": 15}
    (tmp_path / "slow.json").write_text(json.dumps(slow))
    rc, out, err = run(["detect", str(tmp_path / "slow.json"), "--ground", "0"], capsys)
    assert rc == 0 and "COM falls at -2.3 m/s^2" in out and "warning" not in err
    rc, out, _ = run(["info", "twist-jumps", "--json"], capsys)        # (was: "neither a preset nor ...")
    assert rc == 0 and json.loads(out)["frames"] == 76 and len(json.loads(out)["keyframes"]) == 6


def test_module_entry_point():
    r = subprocess.run([sys.executable, "-m", "sketchmotion", "info", "stiff-knee"], capture_output=True, text=True)
    assert r.returncode == 0 and "50 DOFs" in r.stdout


def test_motion_commands_read_deepmimic_clips(tmp_path, capsys):
    """The DeepMimic clips pybullet ships, by name ('deepmimic:jump') or as a .txt file: the
    jump's one flight between two ground stages; a wrong name lists the clips there are."""
    rc, out, err = run(["detect", "deepmimic:jump", "--json", str(tmp_path / "c.json")], capsys)
    doc = json.loads((tmp_path / "c.json").read_text())
    assert rc == 0 and [s["kind"] for s in doc["stages"]] == ["ground", "flight", "ground"]
    assert doc["stages"][1]["fall"] == pytest.approx(-9.41, abs=0.01) and "warning" not in err
    # the run clip's root rises 10 cm and drops 4 cm in one frame: its flights fall at 1.4 g
    rc, out, err = run(["detect", "deepmimic:run"], capsys)
    assert rc == 0 and "COM falls at -13.3 m/s^2" in out
    assert "does not fall at g" in err and "4..11 (-13.3), 16..23 (-13.3)" in err and "faster" in err
    from sketchmotion.io.deepmimic import clip_paths
    rc, out, _ = run(["info", str(clip_paths()["run"]), "--json"], capsys)
    info = json.loads(out)
    assert rc == 0 and info["character"]["dofs"] == 43 and "import" not in info
    rc, _, err = run(["physics", "deepmimic:moonwalk"], capsys)
    assert rc == 2 and "no such DeepMimic clip" in err and "deepmimic:cartwheel" in err
    rc, _, err = run(["detect", "deepmimic:jump", "--character", "child"], capsys)
    assert rc == 2 and "has its own humanoid" in err
    (tmp_path / "notes.txt").write_text("hello")
    rc, _, err = run(["detect", str(tmp_path / "notes.txt")], capsys)
    assert rc == 2 and "not a DeepMimic clip" in err


@needs_mocap
def test_physics_reports_the_between_frames_figures(capsys, tmp_path):
    """--substeps K: the JSON carries the between-frames figures (the API's, per detected
    flight) and stderr says them; a captured person turns at most a few tens of degrees per
    1/30 s at the 99th percentile."""
    from sketchmotion.detect import detect
    from sketchmotion.kinematics.between import between_frames
    path = MOCAP / "sfu_0005_2FeetJump001.bvh"
    rc, out, err = run(["physics", str(path), "--json", "--no-plot", "--substeps", "4"], capsys)
    doc = json.loads(out)["between_frames"]
    m = load_bvh(path).motion
    ref = between_frames(m.character, m.q, m.fps, [(s.kind, s.first, s.last) for s in detect(m).stages], 4)
    assert rc == 0 and doc["substeps"] == 4 and len(doc["flights"]) == len(ref["flights"]) > 5
    assert doc["flight_smooth_com_off_path"] == pytest.approx(ref["flight_smooth_com_off_path"], rel=1e-12)
    assert 5.0 < doc["segment_rotation"]["p99_deg_per_30th_s"] < 40.0
    assert "segment rotation per frame" in err and "smooth COM (x4)" in err


@pytest.mark.parametrize("bad", ["0", "-2", "1001", "2.5", "many"])
def test_physics_refuses_absurd_substeps_before_reading_the_file(bad, capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["physics", str(tmp_path / "missing.bvh"), "--substeps", bad])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "--substeps takes a whole number of samples per frame from 1 to 1000" in err
    assert not (tmp_path / "missing_physics.png").exists()
