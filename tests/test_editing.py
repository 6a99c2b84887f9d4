"""The animator's edits after a first look: retimed stages (section 9) and a later pass that
adds keys to a solved motion (the karate kick)."""
import json

import numpy as np
import pytest
import torch

import sketchmotion as sm
from sketchmotion.errors import SketchError
from sketchmotion.examples import example_passes
from sketchmotion.kinematics import center_of_mass, forward_kinematics
from sketchmotion.motion import load_keyframes
from sketchmotion.problem import ContactPoint
from sketchmotion.retime import parse_durations, retime_sketch, stage_durations
from sketchmotion.synthesis import refine, resolve_sketch, sketch_contacts

G = 9.81


def _rise(sol):
    """(flight seconds from its first to its last frame, the COM's rise from the first frame to
    the apex of the parabola fitted to the flight frames' COM heights, its fitted acceleration)."""
    (a, b), = [(a, b) for k, a, b in sol.problem.stages if k == "flight"]
    y = center_of_mass(sol.problem.character, torch.tensor(sol.motion.q)).numpy()[a:b + 1, 1]
    t = np.arange(len(y)) / sol.problem.fps
    c2, c1, _ = np.polyfit(t, y, 2)
    return t[-1], c1 ** 2 / (-4 * c2), 2 * c2


def test_a_retimed_flight_lasts_as_asked_and_rises_as_physics_says():
    """The broad jump's flight (0.5 s) shrunk to 0.4 s and stretched to 0.6 s: the retimed
    sketch's flight has those lengths to a frame, the other stages keep theirs, and the
    synthesized flights fall at g and rise as their durations say (the rise from takeoff to apex
    is v0^2 / 2g with v0 set by the flight time: 0.6 s against 0.4 s rises (0.6 / 0.4)^2 as
    high, less what the different takeoff and landing heights take)."""
    sk = resolve_sketch("broad-jump")
    _, det = sketch_contacts(sk)
    assert stage_durations(det) == pytest.approx([26 / 30, 15 / 30, 19 / 30])
    rises = {}
    for d in (0.4, 0.6):
        re = retime_sketch(sk, det, {1: d})
        _, found = sketch_contacts(re)
        assert [s.kind for s in found.stages] == ["ground", "flight", "ground"]
        got = stage_durations(found)
        assert got[1] == pytest.approx(d, abs=1 / 30 + 1e-9)
        assert got[0] == pytest.approx(26 / 30, abs=1 / 30 + 1e-9) and got[2] == pytest.approx(19 / 30, abs=1 / 30 + 1e-9)
        sol = sm.synthesize(sk, stage_durations={1: d}, progress=False)
        assert sol.report.status == "converged", sol.report.message
        assert sol.sketch.n_frames == re.n_frames
        T, rise, acc = _rise(sol)
        assert acc == pytest.approx(-G, abs=1e-3)
        rises[d] = (T, rise)
    (Ts, rs), (Tl, rl) = rises[0.4], rises[0.6]
    assert rl > rs
    assert rl / rs == pytest.approx((Tl / Ts) ** 2, rel=0.25)


def test_bad_retiming_is_refused_before_the_solve():
    sk = resolve_sketch("broad-jump")
    _, det = sketch_contacts(sk)
    with pytest.raises(SketchError, match=r"no stage 5 to retime; its stages are 0 ground \(0.867 s\), 1 flight"):
        retime_sketch(sk, det, {5: 0.4})
    with pytest.raises(SketchError, match="stage 1 \\(flight\\) needs a duration of at least one frame"):
        retime_sketch(sk, det, {1: 0.01})
    more = sm.Sketch(sk.character, sk.n_frames, sk.fps, sk.keyframes + (sm.Keyframe(29, {"r_shank:rx": 0.3}),),
                     sk.name, sk.parts)
    with pytest.raises(SketchError, match="the keyframes at frames 29 and 33 both fall on frame 26"):
        retime_sketch(more, det, {1: 1 / 30})
    assert parse_durations(["1=0.4", "0=1"]) == {1: 0.4, 0: 1.0}
    with pytest.raises(ValueError, match="STAGE=SECONDS"):
        parse_durations(["flight:0.4"])


@pytest.fixture(scope="module")
def side_jump():
    return sm.synthesize("karate-kick", progress=False)


def test_the_karate_kick_adds_its_kick_to_the_solved_side_jump(side_jump):
    """Pass 2 keeps pass 1's constraints (the same contact points and stages), meets the kick
    exactly at the peak (a hard key), and stays physical: feet planted within 1 mm, the flight's
    COM at g and its angular momentum constant (kinematics module); the kicking foot out to the
    side."""
    assert side_jump.report.status == "converged"
    sk = side_jump.sketch
    keys = load_keyframes(example_passes("karate-kick")[0], sk)
    kicked = refine(side_jump, keys, progress=False)
    assert kicked.report.status == "converged", kicked.report.message
    pb1, pb2 = side_jump.problem, kicked.problem
    assert pb2.stages == pb1.stages
    contacts = lambda pb: {(t.body, t.local, t.world, t.frames) for t in pb.equalities if isinstance(t, ContactPoint)}  # noqa: E731
    assert contacts(pb2) == contacts(pb1)
    ch = pb2.character
    f = keys[0].frame
    q = kicked.motion.q
    s = ch.dof_index("r_thigh:qw")
    kick = np.asarray(keys[0].values["r_thigh:quat"], float)
    kick /= np.linalg.norm(kick)
    assert abs(abs(q[f, s:s + 4] @ kick) / np.linalg.norm(q[f, s:s + 4]) - 1) < 1e-6
    assert q[f, ch.dof_index("r_shank:rx")] == pytest.approx(keys[0].values["r_shank:rx"], abs=1e-6)
    qual = kicked.quality()
    assert qual["contact_slide"] <= 1e-3 and qual["penetration"] <= 1e-3
    assert qual["flight_com_acceleration_error"] <= 1e-3 and qual["flight_angular_momentum_drift"] <= 1e-4
    fk = forward_kinematics(ch, torch.tensor(q[f:f + 1]))
    foot, pelvis = fk.p[0, ch.body_index("r_foot")].numpy(), fk.p[0, 0].numpy()
    assert abs(foot[0] - pelvis[0]) > 0.7                   # 70 cm out to the side (the key: 75 deg at the hip)
    fk1 = forward_kinematics(ch, torch.tensor(side_jump.motion.q[f:f + 1]))
    assert abs(fk1.p[0, ch.body_index("r_foot"), 0] - fk1.p[0, 0, 0]) < 0.3        # pass 1 did not kick


def test_bad_later_passes_are_refused_before_the_solve(side_jump, tmp_path):
    with pytest.raises(ValueError, match="refine needs a Solution from synthesize"):
        refine(side_jump.motion, [sm.Keyframe(33, {"r_shank:rx": 0.1})])
    with pytest.raises(SketchError, match="unknown"):
        refine(side_jump, [sm.Keyframe(33, {"r_tail:rx": 0.1})])
    bad = tmp_path / "keys.json"
    bad.write_text(json.dumps({"format": "sketchmotion-keys", "keyframes": [{"frame": 99, "values": {"r_shank:rx": 0.1}}]}))
    with pytest.raises(SketchError, match=r"keys.json: .*99.*\(sketch 'karate-kick', 60 frames\)"):
        load_keyframes(bad, side_jump.sketch)
    bad.write_text(json.dumps({"keyframes": []}))
    with pytest.raises(SketchError, match="not a keys file"):
        load_keyframes(bad, side_jump.sketch)
    from sketchmotion.cli import main
    bad.write_text(json.dumps({"format": "sketchmotion-keys", "keyframes": [{"frame": 3, "values": {"tail:rx": 1}}]}))
    assert main(["synthesize", "karate-kick", "-o", str(tmp_path / "out"), "--refine", str(bad), "--quiet"]) == 2
    assert not (tmp_path / "out").exists()
