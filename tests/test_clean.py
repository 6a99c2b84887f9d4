"""Cleaning a captured clip (sketchmotion.capture.clean, ``sketchmotion clean``). The physics is
read back from the written file by another path: the BVH reader builds the character again,
and the COM, the feet and the between-frames figures are computed from that, not from the
solver's terms."""
import json

import numpy as np
import pytest

from conftest import MOCAP, needs_mocap
from sketchmotion.capture.clean import capture_contacts, clean_clip, windows
from sketchmotion.capture.clip import resample
from sketchmotion.character import preset
from sketchmotion.cli import main
from sketchmotion.detect.fall import fitted_fall
from sketchmotion.detect.result import Contact, Detection, Stage
from sketchmotion.errors import SketchmotionError
from sketchmotion.io.bvh import load_bvh, read_bvh_file
from sketchmotion.kinematics.between import between_frames
from sketchmotion.kinematics.chunked import com_path, world_states

CLIP = "bandai1_dash_active_001"      # a dash: six flights, a foot planted between each


def _contact(body, first, last, shape="plane"):
    return Contact(body, "positional", shape, first, last, (0.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                   (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.0, True, 0.0)


def test_one_contact_per_leg_at_a_time_and_no_flicker():
    """A foot's contact keeps the frames it shares with its toes; the toes keep the rest where
    it lasts; contacts under the minimum go; the other leg is untouched."""
    ch = preset("adult-male")
    det = Detection((_contact("l_foot", 0, 9), _contact("l_toes", 6, 15, "point"), _contact("l_toes", 17, 18),
                     _contact("r_foot", 0, 20)), (Stage("ground", 0, 20),), 21, 30.0)
    got = sorted((c.body, c.first, c.last) for c in capture_contacts(ch, det, 3))
    assert got == [("l_foot", 0, 9), ("l_toes", 10, 15), ("r_foot", 0, 20)]


@pytest.mark.parametrize("T, stages, size", [
    (274, [("ground", 0, 97), ("flight", 98, 106), ("ground", 107, 273)], 90),
    (30, [("ground", 0, 5), ("flight", 6, 25), ("ground", 26, 29)], 10),
    (85, [("ground", 0, 2), ("flight", 3, 10), ("ground", 11, 16), ("flight", 17, 25), ("ground", 26, 84)], 20),
])
def test_windows_tile_the_clip_and_never_cut_a_flights_terms(T, stages, size):
    st = [Stage(k, a, b) for k, a, b in stages]
    w = windows(T, st, size)
    assert w[0][0] == 0 and w[-1][1] == T - 1 and all(b + 1 == c for (_, b), (c, _) in zip(w, w[1:]))
    for _, b in w[:-1]:                   # the cut between b and b + 1
        assert all(b + 1 < s.first - 1 or b > s.last + 1 for s in st if s.kind == "flight")
    longest = max(s.last - s.first + 5 for s in st if s.kind == "flight")
    assert all(b - a + 1 <= max(size, longest) + 3 for a, b in w) and all(b - a >= 3 for a, b in w)


@pytest.fixture(scope="module")
def cleaned(tmp_path_factory):
    out = tmp_path_factory.mktemp("clean") / "dash.bvh"
    rc = main(["clean", str(MOCAP / f"{CLIP}.bvh"), "-o", str(out), "--quiet"])
    return rc, out, json.loads(out.with_suffix(".json").read_text())


def _plane_drift(motion, contacts) -> float:
    """The largest drift (m) of a flat-footed contact's body origin over its frames."""
    ch = motion.character
    _, p = world_states(ch, motion.q)
    return max(float(np.linalg.norm(p[c["first"]:c["last"] + 1, ch.body_index(c["body"])]
                                    - p[c["first"]:c["last"] + 1, ch.body_index(c["body"])].mean(0), axis=1).max())
               for c in contacts if c["shape"] == "plane")


@needs_mocap
def test_clean_writes_the_clip_on_its_own_skeleton_names_and_unit(cleaned):
    rc, out, report = cleaned
    assert rc == 0 and report["statuses"] == ["converged"]
    src, got = read_bvh_file(MOCAP / f"{CLIP}.bvh"), read_bvh_file(out)
    assert [j.name for j in got.joints] == [j.name for j in src.joints]
    assert [j.parent for j in got.joints] == [j.parent for j in src.joints]
    for a, b in zip(src.joints[1:], got.joints[1:]):      # the file's own unit, not metres
        np.testing.assert_allclose(b.offset, a.offset, rtol=1e-6, atol=1e-6)
    assert got.frame_time == pytest.approx(1 / 30, rel=1e-6) and got.frames.shape[0] == 85


@needs_mocap
def test_clean_holds_the_feet_and_makes_every_flight_a_free_fall(cleaned):
    """Read back from the written file: each flat-footed contact's foot stays put (the capture's
    drifts by 3 cm), every flight's COM falls at g (the capture's at -10.1 to -10.5 m/s^2) and
    follows its ballistic path between frames too, and no joint moves more than 6 cm."""
    _, out, report = cleaned
    clip = load_bvh(MOCAP / f"{CLIP}.bvh").motion
    before = resample(clip, 30.0)
    after = load_bvh(out).motion
    flights = [s for s in report["stages"] if s["kind"] == "flight"]
    assert len(flights) == 6 and len(report["contacts"]) >= 6
    assert _plane_drift(before, report["contacts"]) > 0.02
    assert _plane_drift(after, report["contacts"]) < 5e-4
    y0, y1 = com_path(before.character, before.q)[:, 1], com_path(after.character, after.q)[:, 1]
    for s in flights:
        assert fitted_fall(y0, 30.0, s["first"], s["last"]) < -10.0
        assert fitted_fall(y1, 30.0, s["first"], s["last"]) == pytest.approx(-9.81, abs=0.05)
    bands = [(s["kind"], s["first"], s["last"]) for s in report["stages"]]
    off0 = between_frames(before.character, before.q, 30.0, bands)["flight_smooth_com_off_path"]
    off1 = between_frames(after.character, after.q, 30.0, bands)["flight_smooth_com_off_path"]
    assert off0 > 0.005 and off1 < 0.0015
    # the report's joint displacements, recomputed from the two files' joint positions
    _, p0 = world_states(before.character, before.q)
    _, p1 = world_states(after.character, after.q)
    d = np.linalg.norm(p1 - p0, axis=2) * 100
    for i, b in enumerate(after.character.bodies):
        assert report["joints"][b.name]["max_cm"] == pytest.approx(d[:, i].max(), abs=0.01)
    assert d.max() < 6.0 and np.sqrt((d ** 2).mean()) < 1.5
    assert report["after"]["skate_m"] < 1e-4 < 0.02 < report["before"]["skate_m"]


def test_clean_refuses_bad_input_and_writes_nothing(tmp_path):
    from test_capture import BVH_NO_LEGS

    from sketchmotion.motion import Motion
    path = tmp_path / "torso.bvh"
    path.write_text(BVH_NO_LEGS)
    with pytest.raises(SketchmotionError, match=r"'torso'.*thigh, shank, foot"):
        clean_clip(load_bvh(path).motion)
    ch = preset("adult-male")
    q = np.tile(ch.default_q(), (30, 1))
    q[:, 1] += np.arange(30) / 30.0
    with pytest.raises(SketchmotionError, match="'rising': nothing in it rests on a floor"):
        clean_clip(Motion(ch, q, 30.0, "rising"))
    with pytest.raises(SketchmotionError, match="fps must be"):
        clean_clip(Motion(ch, q, 30.0, "rising"), fps=60.0)
    assert main(["clean", str(path), "-o", str(tmp_path / "out.bvh"), "--quiet"]) == 2
    assert main(["clean", str(path), "-o", str(tmp_path / "out.json"), "--quiet"]) == 2
    assert not list(tmp_path.glob("out*"))


@needs_mocap
@pytest.mark.parametrize("clip", ["bandai1_dash_active_001", "cmu_01_01_forward_jumps",
                                  "cmu_05_13_small_jetes_pirouette_ccrig", "sfu_0005_JumpRope001"])
def test_a_clip_written_in_its_own_hierarchy_reads_back_the_same_poses(tmp_path, clip):
    """Ground-projected roots (Bandai), position channels replacing offsets (Bandai) or adding to
    them, inches and centimetres: every joint lands where it did, within a micrometre."""
    from sketchmotion.io.bvh import bvh_to_motion, write_bvh_as
    bvh = read_bvh_file(MOCAP / f"{clip}.bvh")
    imp = bvh_to_motion(bvh)
    m = imp.motion.frames(0, 40)
    write_bvh_as(m, bvh, tmp_path / "w.bvh", imp.report.scale)
    back = load_bvh(tmp_path / "w.bvh").motion
    assert [b.name for b in back.character.bodies] == [b.name for b in m.character.bodies]
    _, p0 = world_states(m.character, m.q)
    _, p1 = world_states(back.character, back.q)
    assert np.abs(p1 - p0).max() < 1e-6


@needs_mocap
def test_torch_and_ipopt_clean_a_window_to_the_same_minimum():
    """The clean problem of one flight of the dash (18 frames: a stance, the flight, the next
    stance), solved by the torch solver and by IPOPT on the CasADi twin: the same objective to
    1e-4 relative and the same poses to 2e-3 rad."""
    from sketchmotion.capture.clean import holds, window_problem
    from sketchmotion.capture.clip import reduced
    from sketchmotion.capture.sketch_from import clip_detection
    from sketchmotion.detect.fall import free_flights_only
    from sketchmotion.motion import Motion
    from sketchmotion.solve import SolveOptions, solve
    from sketchmotion.solve.casadi_solver import IpoptOptions
    m = load_bvh(MOCAP / f"{CLIP}.bvh").motion
    ch, cols = reduced(m.character)
    cap = Motion(ch, resample(m, 30.0).q[:, cols], 30.0, m.name)
    det = clip_detection(cap)
    held = holds(cap, capture_contacts(ch, det, 3))
    pb = window_problem(cap, held, list(free_flights_only(det)[0].stages), 12, 29)
    assert [k for k, _, _ in pb.stages] == ["ground", "flight", "ground"]
    qt, _, rt, _ = solve(pb, "torch", pb.q_sketch, None, SolveOptions(progress=False))
    qc, _, rc, _ = solve(pb, "casadi", pb.q_sketch, None, IpoptOptions())
    assert rt.status == rc.status == "converged"
    assert rc.objective == pytest.approx(rt.objective, rel=1e-4)
    assert np.abs(qc - qt).max() < 2e-3
