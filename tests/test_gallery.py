"""The paper's gallery on the other characters (section 9), each a shipped sketch synthesized with
the default options: converged, physical between the frames (read from the rigid bodies, not the
solver's bookkeeping), and what each example is there to show, measured."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import sketchmotion as sm
from sketchmotion.examples import example_names

from physics_checks import assert_physical_between_frames

GALLERY = ("child-broad-jump", "stiff-knee-twist-jumps", "three-legged-side-jump", "three-legged-turn-jump")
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
