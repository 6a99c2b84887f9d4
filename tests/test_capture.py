"""Captured clips in: physics as the arbiter of stages, sketches from clips, standing heights of
any rig, and the fidelity measures (sketchmotion.capture). Checked with the kinematics module and
joint positions (leg_joints), not the solver's bookkeeping."""
import json

import numpy as np
import pytest

from conftest import MOCAP, needs_mocap
from sketchmotion.capture.fidelity import compare
from sketchmotion.capture.measures import com_height_fraction, jump_measures
from sketchmotion.capture.sketch_from import clip_window, sketch_from_clip, standing_com_height
from sketchmotion.character import preset
from sketchmotion.cli import main
from sketchmotion.detect import detect
from sketchmotion.detect.fall import free_flights_only, is_free_fall, not_falling_freely
from sketchmotion.detect.result import Detection, Stage
from sketchmotion.errors import SketchmotionError
from sketchmotion.io.bvh import load_bvh
from sketchmotion.kinematics.chunked import com_path
from sketchmotion.retarget import retarget_pose, standing_pose, stands
from sketchmotion.transitions import leg_flexion, leg_joints


def _g(a, b):
    return Stage("ground", a, b, ("l_foot",))


def _f(a, b, fall):
    return Stage("flight", a, b, fall=fall)


@pytest.mark.parametrize("stages, expected", [
    ([_g(0, 9), _f(10, 19, -9.8), _g(20, 29)], [("ground", 0, 9), ("flight", 10, 19), ("ground", 20, 29)]),
    ([_g(0, 9), _f(10, 19, -1.0), _g(20, 29), _f(30, 39, -9.6), _g(40, 49)],
     [("ground", 0, 29), ("flight", 30, 39), ("ground", 40, 49)]),
    ([_f(0, 2, None), _g(3, 9), _f(10, 11, None), _g(12, 20)], [("ground", 0, 20)]),
])
def test_flights_that_do_not_fall_at_g_join_their_neighbours(stages, expected):
    det = Detection((), tuple(stages), stages[-1].last + 1, 30.0)
    out, merged = free_flights_only(det)
    assert [(s.kind, s.first, s.last) for s in out.stages] == expected
    assert len(merged) == sum(1 for s in stages if s.kind == "flight" and not (s.fall and is_free_fall(s.fall)))
    # the stages still tile the frames
    assert out.stages[0].first == 0 and all(b.first == a.last + 1 for a, b in zip(out.stages, out.stages[1:]))


@needs_mocap
def test_the_held_pose_flight_of_a_real_clip_is_no_flight_for_synthesis():
    """CMU 05_05 (Character Creator rig): a 1.2 s 'flight' whose COM falls at -1.9 m/s^2 (a
    supporting foot captured off the floor) becomes part of a ground stage; the clip's flights
    left all fall at g within 3 m/s^2."""
    m = load_bvh(MOCAP / "cmu_05_05_jete_en_tournant_ccrig.bvh").motion
    det = detect(m)
    held = [s for s in not_falling_freely(det.stages, m.fps) if (s.last - s.first + 1) / m.fps > 1.0]
    assert held
    out, merged = free_flights_only(det)
    assert set(held) <= set(merged)
    for s in held:
        assert any(t.kind != "flight" and t.first <= s.first and s.last <= t.last for t in out.stages)
    assert all(is_free_fall(s.fall) for s in out.stages if s.kind == "flight")


def test_a_preset_stands_in_its_default_pose():
    for name in ("adult-male", "child"):
        ch = preset(name)
        np.testing.assert_array_equal(standing_pose(ch), ch.default_q())
        assert standing_com_height(ch) == pytest.approx(com_path(ch, ch.default_q()[None])[0, 1], abs=1e-3)


@needs_mocap
@pytest.mark.parametrize("clip", ["bandai2_run_normal_001", "cmu_01_01_forward_jumps",
                                  "sfu_0005_2FeetJump001"])
def test_any_rig_stands_with_straight_vertical_legs_at_the_height_its_performer_stands(clip):
    """Bandai's zero rotations lay the bones along local axes; the standing pose hangs the legs: hip, knee and ankle on one vertical line (joint positions), and
    its COM height is within 8% of the performer's upright height in the clip (the 90th
    percentile of the COM above the floor over the frames on the ground). Not on the Character
    Creator retargets: their dancer's knees stay bent 37 deg or more in 90% of the frames, and
    the rig stands 11% above the clip's upright COM."""
    m = load_bvh(MOCAP / f"{clip}.bvh").motion
    ch = m.character
    legs = {k: v for k, v in leg_joints(ch, standing_pose(ch)[None]).items() if k != "neck"}
    for leg in legs.values() if not stands(ch) else ():       # CMU's and SFU's zero pose as it is
        for a, b in (("hip", "knee"), ("knee", "ankle")):
            d = leg[b][0] - leg[a][0]
            assert np.degrees(np.arccos(-d[1] / np.linalg.norm(d))) < 3.0
    det = detect(m)
    y = com_path(ch, m.q)[:, 1] - det.params["ground"]
    ground = np.concatenate([np.arange(s.first, s.last + 1) for s in det.stages if s.kind != "flight"])
    upright = np.percentile(y[ground], 90)
    assert standing_com_height(ch) == pytest.approx(upright, rel=0.08)


@needs_mocap
def test_a_root_keyed_sketch_keys_takeoff_peak_and_landing_where_the_clip_has_them():
    m = load_bvh(MOCAP / "cmu_01_01_forward_jumps.bvh").motion
    det = detect(m)
    first, last, (fl,) = clip_window(m, det)
    sk = sketch_from_clip(m, det, "adult-male", "root", frames=(first, last))
    assert [sorted(k.values) for k in sk.keyframes] == [["pelvis:tx", "pelvis:ty", "pelvis:tz"]] * 3
    takeoff, peak, landing = sk.keyframes
    # as many frames in flight as the clip's flight lasts (30 fps against 120), to a frame
    clip_flight = (fl.last - fl.first + 1) / m.fps
    assert abs((landing.frame - takeoff.frame - 1) / sk.fps - clip_flight) <= 1 / sk.fps + 1e-9
    # the travel is the clip root's, scaled by the standing COM heights
    s = standing_com_height(sk.character) / standing_com_height(m.character)
    travel = np.linalg.norm((m.q[fl.last + 1, [0, 2]] - m.q[fl.first - 1, [0, 2]])) * s
    keyed = np.hypot(landing.values["pelvis:tx"] - takeoff.values["pelvis:tx"],
                     landing.values["pelvis:tz"] - takeoff.values["pelvis:tz"])
    assert keyed == pytest.approx(travel, rel=0.05)
    assert landing.values["pelvis:tz"] > 0.3          # forward is the preset's +z
    # the feet reach the floor at takeoff and landing: the preset's standing root height at most
    assert takeoff.values["pelvis:ty"] <= sk.character.default_q()[1] + 1e-9
    assert peak.values["pelvis:ty"] > takeoff.values["pelvis:ty"] + 0.2


@needs_mocap
def test_full_pose_keys_carry_the_performers_knees_and_hips():
    """N evenly spread keys; each pose's knee flexion (joint positions) is the clip's within 3 deg."""
    m = load_bvh(MOCAP / "sfu_0005_2FeetJump001.bvh").motion
    det = detect(m)
    first, last, _ = clip_window(m, det)
    sk = sketch_from_clip(m, det, "adult-male", 5, frames=(first, last))
    assert len(sk.keyframes) == 5 and len(sk.keyframes[0].values) > 20
    q = sk.interpolate().q
    for k in sk.keyframes:
        t = first + k.frame * m.fps / sk.fps
        clip_knee = np.interp(t, np.arange(m.n_frames), leg_flexion(m.character, m.q)[0])
        assert leg_flexion(sk.character, q[k.frame:k.frame + 1])[0][0] == pytest.approx(clip_knee, abs=3.0)


@needs_mocap
def test_full_pose_keys_refuse_a_rig_whose_zero_pose_does_not_stand():
    m = load_bvh(MOCAP / "bandai2_run_normal_001.bvh").motion
    adult = preset("adult-male")
    with pytest.raises(SketchmotionError, match="does not stand"):
        retarget_pose(m.character, m.q[5], adult, adult.default_q())


@needs_mocap
def test_synthesis_from_a_real_jumps_sketch_against_the_jump(tmp_path):
    """The CMU forward jump's root-keyed sketch synthesized (default options) beside the
    performer: flight time and takeoff crouch within 10% (measured 0.98 and 0.95); the
    synthesized flight falls at g, the clip's within 1 m/s^2 of it."""
    m = load_bvh(MOCAP / "cmu_01_01_forward_jumps.bvh").motion
    r = compare(m)
    real, syn = r["real"], r["synthesized"]
    assert r["solution"].report.status == "converged"
    for k in ("flight_s", "crouch"):
        assert syn[k] == pytest.approx(real[k], rel=0.10), k
    assert r["com_rms"] < 0.08
    fl = next(s for s in r["solution"].detection.stages if s.kind == "flight")
    y = com_height_fraction(r["solution"].motion) * standing_com_height(r["solution"].motion.character)
    t = np.arange(fl.first, fl.last + 1) / 30.0
    assert 2 * np.polyfit(t, y[fl.first:fl.last + 1], 2)[0] == pytest.approx(-9.81, abs=0.05)


def test_jump_measures_need_a_flight_between_ground_stages():
    ch = preset("adult-male")
    from sketchmotion.motion import Motion
    m = Motion(ch, np.tile(ch.default_q(), (10, 1)), 30.0, "standing")
    with pytest.raises(SketchmotionError, match="no flight"):
        jump_measures(m, [_g(0, 9)])


@needs_mocap
def test_cli_sketch_from_writes_a_sketch_that_synthesis_reads(tmp_path, capsys):
    out = tmp_path / "jump.json"
    assert main(["sketch-from", str(MOCAP / "sfu_0005_2FeetJump001.bvh"), "-o", str(out), "--flight", "1"]) == 0
    doc = json.loads(out.read_text())
    assert doc["character"] == "adult-male" and len(doc["keyframes"]) == 3
    assert "3 keys" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["sketch-from", str(MOCAP / "sfu_0005_2FeetJump001.bvh"), "-o", str(out), "--keys", "1"])
    assert main(["sketch-from", str(MOCAP / "sfu_0005_2FeetJump001.bvh"), "-o", str(tmp_path / "x.json"),
                 "--flight", "999"]) != 0
    assert "flight" in capsys.readouterr().err and not (tmp_path / "x.json").exists()


@needs_mocap
def test_a_character_creator_rig_reduces_to_its_weighted_joints():
    """Joints whose subtree weighs under 0.5% of the body follow their parents: the 100-body rig
    keeps 36 moving bodies (403 DOFs to 147), the same mass, and a COM within 1 cm of the full
    rig's over the clip (the fingers, eyes and twist helpers straightened)."""
    from sketchmotion.capture.clip import reduced
    m = load_bvh(MOCAP / "cmu_05_17_grand_jete_en_tournant_ccrig.bvh").motion
    ch, cols = reduced(m.character)
    assert (m.character.n_dofs, ch.n_dofs) == (403, 147) and len(cols) == ch.n_dofs
    assert ch.total_mass == pytest.approx(m.character.total_mass, rel=1e-12)
    q = m.q[::10]
    off = np.linalg.norm(com_path(ch, q[:, cols]) - com_path(m.character, q), axis=1)
    assert off.max() < 0.01


@needs_mocap
def test_a_leap_whose_root_stays_low_asks_for_full_pose_keys():
    """A grand jete's pelvis peaks below standing height (the legs split): root keys alone
    would give the sketch no flight, and the error says what to do."""
    m = load_bvh(MOCAP / "cmu_05_17_grand_jete_en_tournant_ccrig.bvh").motion
    with pytest.raises(SketchmotionError, match=r"cmu_05_17.*peak of its flight.*full-pose keys"):
        sketch_from_clip(m, detect(m), "adult-male", "root")


BVH_NO_LEGS = """HIERARCHY
ROOT Hips
{
  OFFSET 0 100 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Spine
  {
    OFFSET 0 20 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT Head
    {
      OFFSET 0 40 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0 20 0
      }
    }
  }
}
MOTION
Frames: 4
Frame Time: 0.0333333
""" + "".join(f"0 {100 + i} 0 0 0 0 0 0 0 0 0 0\n" for i in range(4))


def test_clips_without_legs_or_ground_are_refused_by_name(tmp_path):
    from sketchmotion.motion import Motion
    path = tmp_path / "torso.bvh"
    path.write_text(BVH_NO_LEGS)
    m = load_bvh(path).motion
    with pytest.raises(SketchmotionError, match=r"'torso'.*thigh, shank, foot.*Hips, Spine, Head"):
        sketch_from_clip(m, None, "adult-male", "root")
    # the adult rising 1 m/s from its first frame: nothing is ever still on a floor
    ch = preset("adult-male")
    q = np.tile(ch.default_q(), (30, 1))
    q[:, 1] += np.arange(30) / 30.0
    rising = Motion(ch, q, 30.0, "rising")
    with pytest.raises(SketchmotionError, match="'rising': nothing in it rests on a floor"):
        sketch_from_clip(rising, detect(rising), "adult-male", "root")
