"""Inputs that are finite but absurd, deep, long or hostile: each refused at the door with the
project's own error naming the file, the line or field and the bound; long clips in frame
chunks that equal the whole-motion reading; output folders that hold one run's files."""
import copy
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import MOCAP, ROOT, needs_mocap
from sketchmotion import SketchmotionError, load_character, preset
from sketchmotion.character.fileformat import character_from_dict, character_to_dict
from sketchmotion.cli import main
from sketchmotion.errors import BVHError, CharacterFileError, SketchError
from sketchmotion.io.bvh import load_bvh, parse_bvh
from sketchmotion.limits import LimitWarning
from sketchmotion.motion import load_sketch, sketch_from_dict
from test_bvh import SMALL

SKETCH = json.loads((ROOT / "sketchmotion" / "examples" / "broad-jump.json").read_text())


def cli(args, capsys):
    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _bvh(tmp_path, text, name="bad.bvh"):
    p = tmp_path / name
    p.write_text(text)
    return p


# ----- magnitudes at the door -----------------------------------------------------------------------
@pytest.mark.parametrize("edit,line,msg", [
    (lambda s: s.replace("0 95 0 0 0 0 10", "1e308 95 0 0 0 0 10"), 33, "beyond 1e+09 file units"),
    (lambda s: s.replace("0 95 0 0 0 0 10", "4e7 95 0 0 0 0 10"), 33, "more than 100000 m"),
    (lambda s: s.replace("2 97 0 0 0 0 30", "4e7 97 0 0 0 0 30"), 35, "more than 100000 m"),
    (lambda s: s.replace("2 97 0 0 0 0 30", "2 97 0 0 0 1e9 30"), 35, "beyond 572958 degrees"),
    (lambda s: s.replace("Frame Time: 0.0333333", "Frame Time: 1e-300"), 32, "between 0.0001 and 1 s"),
    (lambda s: s.replace("Frame Time: 0.0333333", "Frame Time: 5"), 32, "between 0.0001 and 1 s"),
    (lambda s: s.replace("OFFSET 0 -45 0", "OFFSET 0 1e308 0"), 12, "beyond 1e+06 file units"),
    (lambda s: s.replace("OFFSET 0 -45 0", "OFFSET 0 -45000 0"), 10, "more than 10 m"),
    (lambda s: s.replace("Frames: 3", "Frames: 300000000"), 31, "limit of 5,000,000"),
    (lambda s: s.replace("Frames: 3", "Frames: 4000000"), 31, "room for at most"),
])
def test_absurd_bvh_magnitudes_are_refused_with_the_line(edit, line, msg, tmp_path, capsys):
    p = _bvh(tmp_path, edit(SMALL))
    with pytest.raises(BVHError) as e:
        load_bvh(p)
    assert msg in str(e.value) and str(p) in str(e.value)
    if line is not None:
        assert e.value.line == line, str(e.value)
    for command in ("info", "physics", "detect"):      # exit 2 and the same message on every command
        rc, _, err = cli([command, p], capsys)
        assert rc == 2 and msg in err, (command, err)


def test_the_frame_limit_is_an_option(tmp_path, capsys):
    p = _bvh(tmp_path, SMALL)
    with pytest.raises(BVHError, match="more than the limit of 2; raise it with max_frames"):
        load_bvh(p, max_frames=2)
    assert load_bvh(p, max_frames=3).motion.n_frames == 3
    rc, _, err = cli(["info", p, "--max-frames", "2"], capsys)
    assert rc == 2 and "--max-frames" in err


def test_deep_hierarchies_parse_without_recursion_and_absurd_depth_is_refused():
    def chain(depth):
        head = "HIERARCHY\nROOT j0\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        body = "".join(f"JOINT j{k}\n{{\n OFFSET 0 1 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n" for k in range(1, depth))
        tail = "End Site\n{\n OFFSET 0 1 0\n}\n" + "}\n" * depth
        n = 6 + 3 * (depth - 1)
        return head + body + tail + "MOTION\nFrames: 1\nFrame Time: 0.04\n" + " ".join(["0"] * n) + "\n"

    assert len(parse_bvh(chain(250)).joints) == 250          # beyond no recursion limit of ours
    with pytest.raises(BVHError, match=r"nested 257 levels deep, more than 256") as e:
        parse_bvh(chain(2000), path="deep.bvh")
    assert e.value.line == 5 + 4 * 255 + 1 and "deep.bvh" in str(e.value)     # the JOINT line of j256


def _character_doc():
    return character_to_dict(preset("adult-male"))


@pytest.mark.parametrize("edit,field,msg", [
    (lambda d: [b.update(mass=0.0) for b in d["bodies"]], "bodies[*].mass", "add up to 0 kg"),
    (lambda d: d["bodies"][3].update(mass=1e308), "bodies[3]", "more than 10,000 kg"),
    (lambda d: d["bodies"][3].update(offset=[0, 1e308, 0]), "bodies[3]", "more than 10 m long"),
    (lambda d: d["bodies"][3].update(com=[0, 50, 0]), "bodies[3]", "more than 10 m long"),
    (lambda d: d["bodies"][3].update(inertia=[1e300, 1e300, 1e300]), "bodies[3]", "inertia entries"),
    (lambda d: d["bodies"][3]["shapes"][0]["capsule"].update(radius=1e-9), "bodies[3]", "at least 0.0001 m"),
])
def test_absurd_character_magnitudes_name_the_field(edit, field, msg, tmp_path):
    d = _character_doc()
    edit(d)
    p = tmp_path / "c.json"
    p.write_text(json.dumps(d))
    with pytest.raises(CharacterFileError) as e:
        load_character(p)
    assert msg in str(e.value) and str(p) in str(e.value) and field in str(e.value)


@pytest.mark.parametrize("edit,msg", [
    (lambda d: d.update(fps=1e9), "fps: 1e+09 is outside 1 .. 10,000 frames per second"),
    (lambda d: d.update(frames=True), "frames: expected a number, got True"),
    (lambda d: d.update(fps="30"), "fps: expected a number"),
    (lambda d: d["keyframes"][0].update(values=[1, 2]), "values must be an object of DOF name: value"),
    (lambda d: d["keyframes"][0]["values"].update({"pelvis:ty": 1e300}), "beyond 100000 m"),
    (lambda d: d["keyframes"][0]["values"].update({"l_shank:rx": 1e6}), "beyond 10000 rad"),
    (lambda d: d.update(frames=100_000), "100,000 frames, more than the limit of 20,000"),
])
def test_absurd_sketches_are_refused(edit, msg, tmp_path):
    d = copy.deepcopy(SKETCH)
    edit(d)
    p = tmp_path / "s.json"
    p.write_text(json.dumps(d))
    with pytest.raises(SketchError) as e:
        load_sketch(p)
    assert msg in str(e.value) and str(p) in str(e.value)


def test_long_sketches_warn_with_an_estimate_and_the_limit_can_be_raised(tmp_path):
    d = copy.deepcopy(SKETCH)
    d["frames"] = 2500
    with pytest.warns(LimitWarning, match=r"2,500 frames: the solve needs about \d+\.\d GB and \d+ min"):
        sk = sketch_from_dict(d)
    assert sk.n_frames == 2500
    d["frames"] = 30_000
    with pytest.raises(SketchError, match="raise it with max_frames"):
        sketch_from_dict(d)
    with pytest.warns(LimitWarning):
        assert sketch_from_dict(d, max_frames=30_000).n_frames == 30_000


def test_empty_and_mistyped_files_get_their_own_messages(tmp_path, capsys):
    empty = tmp_path / "empty.json"
    empty.write_text("")
    with pytest.raises(SketchError, match="the file is empty"):
        load_sketch(empty)
    rc, _, err = cli(["physics", empty], capsys)
    assert rc == 2 and "the file is empty" in err and "MOTION" not in err
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(SketchError, match="nested too deeply"):
        load_sketch(deep)
    with pytest.raises(CharacterFileError, match="nested too deeply"):
        load_character(deep)


def test_a_massless_character_is_refused_by_synthesize():
    import dataclasses

    from sketchmotion import Character, synthesize
    from sketchmotion.errors import CharacterError
    ch = preset("adult-male")
    light = Character("light", tuple(dataclasses.replace(b, mass=0.0, inertia=((0,) * 3,) * 3) for b in ch.bodies))
    with pytest.raises(CharacterError, match="add up to 0 kg"):
        synthesize("broad-jump", light, progress=False)


# ----- fuzz: only the project's own exceptions come out ---------------------------------------------
_json = st.recursive(st.none() | st.booleans() | st.integers(-10**12, 10**12)
                     | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
                     lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
                     max_leaves=12)


def _paths(doc, prefix=()):
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, prefix + (i,))


def _mutate(doc, picks, values):
    doc = copy.deepcopy(doc)
    for pick, value in zip(picks, values):
        paths = list(_paths(doc))
        path = paths[pick % len(paths)]
        if not path:
            doc = value
            continue
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        if isinstance(value, str) and value == "" and isinstance(parent, dict):
            del parent[path[-1]]                       # a missing field
        else:
            parent[path[-1]] = value
    return doc


# seeded (the same cases every run); SKETCHMOTION_FUZZ=N runs N fresh random cases per test instead
_FRESH = int(os.environ.get("SKETCHMOTION_FUZZ", "0"))
FUZZ = settings(max_examples=_FRESH or 300, deadline=None, derandomize=not _FRESH, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@FUZZ
@given(st.lists(st.integers(0, 10**6), min_size=1, max_size=3), st.lists(_json, min_size=3, max_size=3))
def test_fuzzed_sketches_raise_only_sketch_errors(picks, values):
    doc = _mutate(SKETCH, picks, values)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LimitWarning)
        try:
            sketch_from_dict(doc, max_frames=5_000)
        except SketchError:
            pass


_CHAR = character_to_dict(preset("child"))


@FUZZ
@given(st.lists(st.integers(0, 10**6), min_size=1, max_size=3), st.lists(_json, min_size=3, max_size=3))
def test_fuzzed_characters_raise_only_character_file_errors(picks, values):
    try:
        character_from_dict(_mutate(_CHAR, picks, values), path="fuzz.json")
    except CharacterFileError:
        pass


_number = st.sampled_from(["1e308", "-1e308", "1e-300", "0", "-0", "nan", "inf", "1e9", "123456789012345678901234567890",
                           "0x10", "1_000", "", "-", "1e", "3.5", "-45000", "999999"])


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 10**6), _number), min_size=1, max_size=4))
def test_fuzzed_bvh_numbers_raise_only_project_errors(tmp_path_factory, edits):
    """The reader end to end (parse, units, character, poses) on files whose numbers are
    replaced by absurd ones: a Motion or the project's own exception, nothing else."""
    toks = SMALL.split(" ")
    for pos, value in edits:
        i = pos % len(toks)
        lines = toks[i].split("\n")
        lines[0] = value
        toks[i] = "\n".join(lines)
    p = tmp_path_factory.mktemp("fz") / "f.bvh"
    p.write_text(" ".join(toks))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            imp = load_bvh(p)
        except SketchmotionError:
            return
    assert np.all(np.isfinite(imp.motion.q)) and np.all(np.abs(imp.motion.q[:, :3]) <= 1e5)


# ----- long clips: chunks equal the whole --------------------------------------------------------
@needs_mocap
def test_chunked_reading_equals_the_whole_motion(monkeypatch):
    """BVH conversion, physics, detection and the between-frames figures in chunks of 7 frames
    (halo and chunk seams everywhere) equal the same in one piece."""
    import sketchmotion.io.bvh as bvh
    import sketchmotion.kinematics.between as between
    import sketchmotion.kinematics.chunked as chunked
    from sketchmotion.detect import detect

    path = MOCAP / "sfu_0005_2FeetJump001.bvh"

    def everything():
        m = load_bvh(path).motion
        m = m.frames(0, min(m.n_frames, 400))
        det = detect(m)
        stages = [(s.kind, s.first, s.last) for s in det.stages]
        return m, m.physics(), det, between.between_frames(m.character, m.q, m.fps, stages)

    m1, p1, d1, b1 = everything()
    monkeypatch.setattr(bvh, "_CHUNK", 7)
    monkeypatch.setattr(chunked, "CHUNK", 7)
    m2, p2, d2, b2 = everything()
    np.testing.assert_allclose(m2.q, m1.q, rtol=0, atol=1e-12)
    for k in p1:
        np.testing.assert_allclose(p2[k], p1[k], rtol=1e-12, atol=1e-10)
    assert [(c.body, c.first, c.last) for c in d2.contacts] == [(c.body, c.first, c.last) for c in d1.contacts]
    assert [(s.kind, s.first, s.last) for s in d2.stages] == [(s.kind, s.first, s.last) for s in d1.stages]
    assert any(k == "flight" for k, _, _ in [(s.kind, s.first, s.last) for s in d1.stages])
    r1, r2 = b1["segment_rotation"], b2["segment_rotation"]
    assert r2["max_body"] == r1["max_body"] and r2["max_frame"] == r1["max_frame"]
    assert r2["max_deg"] == pytest.approx(r1["max_deg"], rel=1e-12) and r2["p99_deg"] == pytest.approx(r1["p99_deg"], rel=1e-12)
    assert len(b2["flights"]) == len(b1["flights"]) >= 1
    for f1, f2 in zip(b1["flights"], b2["flights"]):
        assert f1.keys() == f2.keys()
        for k in f1:
            np.testing.assert_allclose(f2[k], f1[k], rtol=1e-9, atol=1e-12, err_msg=k)


def test_a_flight_window_gives_the_whole_motions_spline():
    """The between-frames figures read each flight through a window of SPLINE_MARGIN frames on
    either side; on a motion much longer than that they equal the reading of the whole."""
    import sketchmotion.kinematics.between as between
    from sketchmotion.kinematics.chunked import world_states
    ch = preset("adult-male")
    rng = np.random.default_rng(3)
    T = 160
    q = np.tile(ch.default_q(), (T, 1))
    q += 0.05 * np.cumsum(rng.normal(size=q.shape), axis=0) / np.sqrt(T)
    stages = [("ground", 0, 69), ("flight", 70, 89), ("ground", 90, T - 1)]
    windowed = between.between_frames(ch, q, 30.0, stages)["flights"][0]
    Cs, s = between.smooth_com(ch, q, 8)                     # the whole motion's spline
    C = between._coms(ch, *world_states(ch, q))[1]
    fr = np.arange(70, 90)
    c0, v0 = between.ballistic_fit(C[fr], (fr - 70) / 30.0)
    inside = (s >= 70) & (s <= 89)
    tau = (s[inside] - 70) / 30.0
    path = c0 + np.outer(tau, v0) + 0.5 * np.outer(tau ** 2, between.GRAVITY)
    whole = float(np.linalg.norm(Cs[inside] - path, axis=1).max())
    assert windowed["smooth_com_off_path"] == pytest.approx(whole, rel=1e-8)


# ----- the output folder is one run's --------------------------------------------------------------
def test_run_folder_checks_before_the_work_and_swaps_in_one_step(tmp_path):
    from sketchmotion.io.outdir import OutputFolderError, RunFolder

    target = tmp_path / "out"
    (target / "motion.bvh").mkdir(parents=True)
    with pytest.raises(OutputFolderError, match="motion.bvh: is a folder"):
        RunFolder(target, ["motion.bvh"])
    (target / "motion.bvh").rmdir()
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputFolderError, match="is not a folder"):
        RunFolder(tmp_path / "f", ["a"])
    fresh = tmp_path / "not" / "yet"
    RunFolder(fresh, ["motion.bvh"])
    assert not (tmp_path / "not").exists()                  # nothing made by the checks
    # an earlier run's files and the user's own
    for name, text in (("motion.bvh", "old"), ("report.json", "old"), ("motion.mp4", "old"), ("notes.txt", "mine")):
        (target / name).write_text(text)
    (target / "mocap").mkdir()
    run = RunFolder(target, ["motion.bvh", "report.json"])
    with run:
        run.path("motion.bvh").write_text("new")
        assert (target / "motion.bvh").read_text() == "old"  # nothing changes until the swap
        run.path("report.json").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["mocap", "motion.bvh", "notes.txt", "report.json"]
    assert (target / "motion.bvh").read_text() == "new" and (target / "notes.txt").read_text() == "mine"
    assert not list(tmp_path.glob(".out.sm-*"))
    # a run that fails while writing leaves the folder as it was
    run = RunFolder(target, ["motion.bvh", "report.json"])
    with pytest.raises(RuntimeError), run:
        run.path("motion.bvh").write_text("newer")
        raise RuntimeError("killed")
    assert (target / "motion.bvh").read_text() == "new" and not list(tmp_path.glob(".out.sm-*"))
    # a killed run's staging folder is removed by the next run
    (tmp_path / ".out.sm-deadbeef").mkdir()
    with RunFolder(target, ["motion.bvh"]) as run:
        run.path("motion.bvh").write_text("newest")
    assert not list(tmp_path.glob(".out.sm-*")) and (target / "motion.bvh").read_text() == "newest"


def test_synthesize_cli_writes_one_runs_folder(tmp_path, capsys, monkeypatch):
    import sketchmotion.synthesis
    out = tmp_path / "out"
    # validation fails: no folder is made
    rc, _, err = cli(["synthesize", "broad-jump", "-o", out, "--weight", "nonsense=1"], capsys)
    assert rc == 2 and not out.exists()
    (out / "motion.bvh").mkdir(parents=True)
    solved = []
    real = sketchmotion.synthesis.synthesize
    monkeypatch.setattr(sketchmotion.synthesis, "synthesize", lambda *a, **k: solved.append(1) or real(*a, **k))
    rc, _, err = cli(["synthesize", "broad-jump", "-o", out, "--quiet", "--no-prior"], capsys)
    assert rc == 2 and "motion.bvh: is a folder" in err and not solved           # before the solve
    assert not list(out.glob("*.tmp"))
    (out / "motion.bvh").rmdir()
    (out / "motion.mp4").write_text("a previous run's video")
    rc, _, err = cli(["synthesize", "broad-jump", "-o", out, "--quiet", "--no-prior", "--max-iterations", "2"], capsys)
    assert rc in (0, 3) and solved, err
    assert sorted(p.name for p in out.iterdir()) == ["momentum.png", "motion.bvh", "poses.png", "report.json"]


def test_ctrl_c_during_start_up_ends_quietly(tmp_path):
    exe = Path(sys.executable).with_name("sketchmotion")
    proc = subprocess.Popen([str(exe), "info", "adult-male"], stderr=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)
    maps = Path(f"/proc/{proc.pid}/maps")
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:   # wait until torch is being imported
        try:
            if "libtorch" in maps.read_text():
                break
        except OSError:
            pass
        time.sleep(0.01)
    if proc.poll() is not None:
        pytest.skip("the command finished before torch was loaded")
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err, err


def test_absurd_deepmimic_clips_are_refused(tmp_path):
    from sketchmotion.io.deepmimic import DeepMimicError, deepmimic_character, load_deepmimic
    frame = [1 / 30] + deepmimic_character().default_q().tolist()      # duration, then the pose
    ok = tmp_path / "ok.txt"
    ok.write_text(json.dumps({"Frames": [frame] * 5}))
    assert load_deepmimic(ok).n_frames == 5

    def zero_root_quaternion(f):
        f[4:8] = [0.0] * 4

    for edit, msg in ((lambda f: f.__setitem__(0, 1e-300), "duration 1e-300 s is outside"),
                      (lambda f: f.__setitem__(2, 1e300), "beyond 100000"),
                      (zero_root_quaternion, "zero quaternion")):
        frames = [list(frame) for _ in range(5)]
        edit(frames[1])
        p = tmp_path / "bad.txt"
        p.write_text(json.dumps({"Frames": frames}))
        with pytest.raises(DeepMimicError, match=msg):
            load_deepmimic(p)
