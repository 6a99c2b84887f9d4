"""The paper's gallery on the other characters (section 9), each a shipped sketch synthesized with
the default options: converged, physical between the frames (read from the rigid bodies, not the
solver's bookkeeping), and what each example is there to show, measured."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import sketchmotion as sm
from sketchmotion.examples import example_names
from sketchmotion.kinematics.between import body_angular_momenta
from sketchmotion.kinematics.chunked import com_path, world_states

from physics_checks import assert_physical_between_frames

GALLERY = ("hopscotch", "zig-zag", "sharp-turns", "split-leap", "running", "child-broad-jump", "stiff-knee-twist-jumps", "three-legged-side-jump",
           "three-legged-turn-jump")
SOLVED: dict[str, object] = {}


def solved(name: str, character: str | None = None):
    key = f"{name}@{character}"
    if key not in SOLVED:
        SOLVED[key] = sm.synthesize(name, character=character, progress=False)
    return SOLVED[key]


def pelvis_yaw(sol) -> np.ndarray:
    """The pelvis's heading (deg, unwrapped) per frame: the Y angle of a Y-X-Z decomposition."""
    ch, q = sol.motion.character, sol.motion.q
    s = ch.dof_index(f"{ch.bodies[0].name}:qw")
    yaw = Rotation.from_quat(q[:, s:s + 4], scalar_first=True).as_euler("YXZ")[:, 0]
    return np.degrees(np.unwrap(yaw))


def landing_twists(sol) -> list[float]:
    """Per landing (a constrained stage after a flight), how far the pelvis's heading swings
    over it (deg, max - min)."""
    st = [tuple(s) for s in sol.problem.stages]
    yaw = pelvis_yaw(sol)
    return [float(np.ptp(yaw[a:b + 1])) for i, (k, a, b) in enumerate(st) if k != "flight" and i and st[i - 1][0] == "flight"]


def test_the_gallery_ships():
    assert set(GALLERY) <= set(example_names())


@pytest.mark.slow
@pytest.mark.parametrize("name", GALLERY)
def test_a_gallery_example_converges_and_holds_its_physics_between_the_frames(name):
    sol = solved(name)
    assert sol.report.status == "converged", sol.report.message
    q = sol.quality()
    assert q["flight_com_acceleration_error"] <= 1e-3
    assert_physical_between_frames(q["between_frames"])


@pytest.mark.slow
def test_the_three_legged_creature_turns_half_round_on_its_three_feet():
    sol = solved("three-legged-turn-jump")
    turn = pelvis_yaw(sol)[-1] - pelvis_yaw(sol)[0]
    assert abs(abs(turn) - 180.0) <= 10.0, turn
    feet = {c.body for c in sol.detection.contacts if c.support}
    assert "m_foot" in feet                                     # the third foot takes part
    side = solved("three-legged-side-jump")
    ch = side.motion.character
    x = side.motion.q[:, ch.dof_index("pelvis:tx")]
    assert abs(x[-1] - x[0]) >= 0.5                            # sideways, as keyed


@pytest.mark.slow
def test_the_stiff_knee_character_twists_its_pelvis_more_at_landing_than_the_adult():
    stiff = landing_twists(solved("stiff-knee-twist-jumps"))
    adult = landing_twists(solved("twist-jumps"))
    assert len(stiff) == len(adult) == 2
    assert max(stiff) > max(adult), (stiff, adult)


@pytest.mark.slow
def test_the_childs_transition_poses_scaled_by_equation_7_stay_within_its_reach():
    sol = solved("child-broad-jump")
    (used,) = sol.report.prior_examples
    assert used["examples"] and set(used["ik_mm"]) == {"takeoff", "landing"}
    assert max(used["ik_mm"].values()) <= 10.0, used


@pytest.mark.slow
def test_hopscotch_hops_twice_on_one_foot_then_jumps_on_both_and_turns_half_round():
    """Two hops on the right foot (only the left knee keyed, bent), a broad jump on both feet, a
    half-turn jump: the left foot's sole stays at least 2 cm over the floor through the hops'
    ground stages (the swing margin) and only the right foot holds there; four flights; the
    last one turns the pelvis 180 +- 10 deg."""
    import torch
    from sketchmotion.character.geometry import sole_points
    from sketchmotion.kinematics import forward_kinematics

    sol = solved("hopscotch")
    st = [tuple(s) for s in sol.problem.stages]
    assert [k for k, _, _ in st].count("flight") == 4
    ch = sol.motion.character
    with torch.no_grad():
        fk = forward_kinematics(ch, sol.motion.tensor())
    i = ch.body_index("l_foot")
    pts = np.asarray(sole_points(ch.bodies[i]))
    y = (np.einsum("tij,kj->tki", fk.R.numpy()[:, i], pts)[..., 1] + fk.p.numpy()[:, i, 1][:, None]).min(axis=1)
    hops = [(a, b) for k, a, b in st[:3] if k != "flight"]
    assert min(y[a:b + 1].min() for a, b in hops) >= 0.02 - 1e-4
    one_foot = {c.body for c in sol.detection.contacts if c.support and c.first <= hops[1][1] and c.last >= hops[1][0]}
    assert one_foot and all(b.startswith("r_") for b in one_foot), one_foot
    turn = pelvis_yaw(sol)[st[-1][1]] - pelvis_yaw(sol)[st[-3][2]]
    assert abs(abs(turn) - 180.0) <= 10.0, turn


@pytest.mark.slow
def test_zig_zag_hops_left_and_right_facing_where_each_hop_goes():
    """Four two-foot hops keyed 30 degrees left, right, left, right of the first heading: each
    flight's COM travels that way (its horizontal displacement's angle from +z) and the pelvis
    lands facing it, within 10 degrees."""
    from sketchmotion.kinematics.chunked import com_path

    sol = solved("zig-zag")
    st = [tuple(s) for s in sol.problem.stages]
    flights = [(a, b) for k, a, b in st if k == "flight"]
    assert len(flights) == 4
    com = com_path(sol.motion.character, sol.motion.q)
    yaw = pelvis_yaw(sol)
    for (a, b), want in zip(flights, (30.0, -30.0, 30.0, -30.0)):
        d = com[b + 1] - com[a - 1]
        assert np.degrees(np.arctan2(d[0], d[2])) == pytest.approx(want, abs=10.0)
        assert yaw[b + 1] - yaw[0] == pytest.approx(want, abs=10.0)


@pytest.mark.slow
def test_sharp_turns_turn_a_right_angle_in_each_jump_and_go_the_new_way():
    """Two jumps, each turning 90 degrees in the air (takeoff facing +z, landing facing +x,
    then facing -z): each flight turns the pelvis 90 +- 10 degrees (the whole motion 179.6
    measured) and the second flight's COM travels along the heading the first landed in
    (+x), within 10 degrees."""
    from sketchmotion.kinematics.chunked import com_path

    sol = solved("sharp-turns")
    st = [tuple(s) for s in sol.problem.stages]
    flights = [(a, b) for k, a, b in st if k == "flight"]
    assert len(flights) == 2
    yaw = pelvis_yaw(sol)
    com = com_path(sol.motion.character, sol.motion.q)
    for (a, b), want in zip(flights, (0.0, 90.0)):
        assert yaw[b + 1] - yaw[a - 1] == pytest.approx(90.0, abs=10.0)
        d = com[b + 1] - com[a - 1]
        assert np.degrees(np.arctan2(d[0], d[2])) == pytest.approx(want, abs=10.0)


@pytest.mark.slow
def test_the_split_leap_spreads_the_thighs_at_its_peak_and_lands_them_together():
    """A Russian split: the thighs keyed 70 degrees out to each side at the peak. Measured from
    the joint positions (hip to knee), they open at least 120 degrees there (measured 138.9), and
    stand within 30 of parallel on the ground before takeoff and after landing."""
    from sketchmotion.transitions import leg_joints

    sol = solved("split-leap")
    j = leg_joints(sol.motion.character, sol.motion.q)
    left, right = (j[k]["knee"] - j[k]["hip"] for k in j if k != "neck")
    spread = np.degrees(np.arccos(np.clip(np.sum(left * right, -1) / np.linalg.norm(left, axis=-1)
                                          / np.linalg.norm(right, axis=-1), -1, 1)))
    peak = next(k.frame for k in sol.sketch.keyframes if "l_thigh:quat" in k.values and k.values["l_thigh:quat"][0] < 0.99)
    assert spread[peak] >= 120.0
    st = [tuple(s) for s in sol.problem.stages]
    assert spread[st[0][1]] <= 30.0 and spread[st[-1][2]] <= 30.0


def yaw_momentum_by_part(sol) -> dict[str, np.ndarray]:
    """Each part's share of the angular momentum about the vertical through the whole-body COM
    (kg m^2/s) at the inner frames, read rigidly by central differences
    (:func:`~sketchmotion.kinematics.between.body_angular_momenta`): 'legs' (thighs to toes),
    'arms', 'trunk' (the rest)."""
    ch = sol.motion.character
    per = body_angular_momenta(ch, sol.motion.q, sol.motion.fps)[..., 1]
    part = {"legs": ("thigh", "shank", "foot", "toes"), "arms": ("upper_arm", "forearm", "hand")}
    out = {k: per[:, [i for i, b in enumerate(ch.bodies) if b.segment in segs]].sum(1) for k, segs in part.items()}
    out["trunk"] = per.sum(1) - out["legs"] - out["arms"]
    return out


@pytest.mark.slow
def test_running_begins_and_ends_mid_stride_and_its_arms_counter_the_legs():
    """Four strides on alternating feet, the upper body not keyed, beginning and ending in mid
    stance (not at rest). In every flight the arms' angular momentum about the vertical mirrors
    the legs. (correlation -0.87 measured, under -0.5 asked); the shoulder line's yaw rate runs
    against the pelvis's (correlation -0.10 measured, negative asked)."""
    sol = solved("running")
    st = [tuple(s) for s in sol.problem.stages]
    assert [k for k, _, _ in st] == ["ground", "flight"] * 4 + ["ground"]
    # each stance on one foot, alternating: right, left, right, left, right
    sides = []
    for k, a, b in st[::2]:
        held = {c.body[0] for c in sol.detection.contacts if c.support and c.first <= b and c.last >= a}
        assert len(held) == 1, (a, b, held)
        sides += held
    assert sides == ["r", "l", "r", "l", "r"]
    # moving at both ends: the COM at 2-3 m/s in the first and last intervals
    com = com_path(sol.motion.character, sol.motion.q)
    speeds = np.linalg.norm(np.diff(com, axis=0), axis=1) * sol.motion.fps
    assert 2.0 <= speeds[0] <= 3.0 and 2.0 <= speeds[-1] <= 3.0, (speeds[0], speeds[-1])
    assert not any(t.name.startswith("at_rest") for t in sol.problem.equalities)
    # the prior's landings it cannot reach with the support held keep the sketch's pose, and say why
    far = [(e, pose) for e in sol.report.prior_examples for pose, mm in e.get("ik_mm", {}).items() if mm > 100.0]
    assert far and all("out of reach" in e["fallback"][pose] and e[pose] not in sol.transition_poses for e, pose in far)
    L = yaw_momentum_by_part(sol)
    flight = np.zeros(len(com) - 2, bool)
    for k, a, b in st:
        if k == "flight":
            flight[a - 1:b] = True                    # inner frames a..b (index f - 1)
    assert np.corrcoef(L["legs"][flight], L["arms"][flight])[0, 1] < -0.5
    ch, q = sol.motion.character, sol.motion.q
    p = world_states(ch, q)[1]

    def line_yaw(a, b):
        d = p[:, ch.body_index(a)] - p[:, ch.body_index(b)]
        return np.unwrap(np.arctan2(d[:, 0], d[:, 2]))
    shoulders = np.diff(line_yaw("l_upper_arm", "r_upper_arm"))
    assert np.corrcoef(shoulders, np.diff(np.radians(pelvis_yaw(sol))))[0, 1] < 0.0
