"""The between-frames checks (sketchmotion.kinematics.between): each reads the frames another way
than the spacetime problem, so each is held here against exact motions and an exact quantity."""
import numpy as np
import pytest
import torch

import sketchmotion as sm
from sketchmotion.examples import example_path
from sketchmotion.kinematics import momentum
from sketchmotion.kinematics.between import (MAX_SUBSTEPS, between_frames, check_substeps, rigid_angular_momentum,
                                             segment_rotation, smooth_com)
from sketchmotion.problem import Problem, SegmentRotation, build_problem, evaluate
from sketchmotion.rotations_numpy import quat_multiply
from physics_checks import assert_physical_between_frames


def _spinning(ch, T, fps, rate, axis, v0=(0.0, 0.0, 0.0), c0=(0.0, 1.0, 0.0), g=0.0):
    """The character in its default pose turning about ``axis`` (unit, world) at ``rate`` rad/s,
    its root on the path c0 + v0 t + g t^2 / 2 (m); q (T, n) and the exact joint velocities."""
    t = np.arange(T) / fps
    q = np.tile(ch.default_q(), (T, 1))
    qdot = np.zeros_like(q)
    axis = np.asarray(axis, dtype=np.float64)
    half = 0.5 * rate * t
    turn = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * axis], 1)
    q0 = q[0, 3:7].copy()
    q[:, 3:7] = quat_multiply(turn, np.broadcast_to(q0, turn.shape))
    # d/dt (turn * q0) = (0, rate axis / 2) * turn * q0 in the world frame
    w = np.concatenate([[0.0], 0.5 * rate * axis])
    qdot[:, 3:7] = quat_multiply(np.broadcast_to(w, q[:, 3:7].shape), q[:, 3:7])
    q[:, :3] = np.asarray(c0) + np.outer(t, v0) + 0.5 * np.outer(t ** 2, [0.0, g, 0.0])
    qdot[:, :3] = np.asarray(v0) + np.outer(t, [0.0, g, 0.0])
    return q, qdot


def test_segment_rotation_reads_a_known_spin():
    ch = sm.preset("adult-male")
    rate = np.radians(450.0)                                      # 15 degrees a frame at 30 fps
    q, _ = _spinning(ch, 12, 30.0, rate, [0.0, 0.6, 0.8])
    r = segment_rotation(ch, q, 30.0)
    assert r["max_deg"] == pytest.approx(15.0, abs=1e-9)
    assert r["max_deg_per_s"] == pytest.approx(450.0, abs=1e-7)
    assert r["p99_deg"] == pytest.approx(15.0, abs=1e-9)           # every body turns with the root
    # at 60 fps the same spin is 7.5 degrees a frame and still 15 per 1/30 s
    q60, _ = _spinning(ch, 24, 60.0, rate, [0.0, 0.6, 0.8])
    r60 = segment_rotation(ch, q60, 60.0)
    assert r60["max_deg"] == pytest.approx(7.5, abs=1e-9)
    assert r60["p99_deg_per_30th_s"] == pytest.approx(15.0, abs=1e-9)
    # one fast segment is found by name and frame
    q2 = np.tile(ch.default_q(), (5, 1))
    q2[3, ch.dof_index("r_forearm:rx")] += np.radians(100.0)
    r2 = segment_rotation(ch, q2, 30.0)
    assert r2["max_body"] in ("r_forearm", "r_hand") and r2["max_frame"] in (2, 3)
    assert r2["max_deg"] == pytest.approx(100.0, abs=1e-9)


@pytest.mark.parametrize("preset", ["adult-male", "child", "three-legged"])
def test_rigid_central_differences_of_a_steady_spin_converge_to_the_exact_momentum(preset):
    """A rigid character spinning steadily about its root while its COM flies: against the
    exact momentum (joint velocities through the tree, :func:`momentum`), the log map reads each
    body's spin exactly and the COMs' chords lose (w h)^2 / 6 of the orbit: the error falls 4x
    when the frame rate doubles, and is under 0.2% at 120 fps for 300 deg/s."""
    ch = sm.preset(preset)
    errs = []
    for fps in (30.0, 60.0, 120.0):
        q, qdot = _spinning(ch, 9, fps, np.radians(300.0), [0.28, 0.96, 0.0], v0=(0.3, 2.0, 1.0), g=-9.81)
        L = rigid_angular_momentum(ch, q, fps)
        exact = momentum(ch, torch.tensor(q), torch.tensor(qdot)).angular.numpy()[1:-1]
        assert np.abs(exact).max() > 1.0
        errs.append(np.abs(L - exact).max() / np.abs(exact).max())
    assert 3.8 < errs[0] / errs[1] < 4.2 and 3.8 < errs[1] / errs[2] < 4.2
    assert errs[2] < 2e-3


def test_rigid_central_differences_converge_at_second_order_on_a_moving_pose():
    """Joints moving too: the error against the exact momentum falls about 4x when the frame
    rate doubles."""
    ch = sm.preset("adult-female")
    rng = np.random.default_rng(5)
    n = ch.n_dofs
    amp, freq = rng.normal(scale=0.4, size=n), rng.uniform(0.5, 2.0, size=n)
    lin = np.array([not (ch.dof_names[i].endswith(("qw", "qx", "qy", "qz"))) for i in range(n)])
    errs = []
    for fps in (60.0, 120.0):
        t = np.arange(-2, int(0.5 * fps) + 3) / fps
        q = np.tile(ch.default_q(), (len(t), 1)).astype(np.float64)
        q[:, lin] += amp[lin] * np.sin(freq[lin] * t[:, None])
        qdot = np.zeros_like(q)
        qdot[:, lin] = amp[lin] * freq[lin] * np.cos(freq[lin] * t[:, None])
        L = rigid_angular_momentum(ch, q, fps)
        exact = momentum(ch, torch.tensor(q), torch.tensor(qdot)).angular.numpy()[1:-1]
        errs.append(np.abs(L - exact).max())
    assert 3.0 < errs[0] / errs[1] < 5.0


def test_the_smooth_com_of_a_ballistic_rigid_flight_stays_on_its_path():
    """Root on a parabola, pose fixed: the cubic spline of the translations holds the parabola,
    so the interpolated COM is on the ballistic path to rounding; a kink between two frames is
    seen between them and not at the frames."""
    ch = sm.preset("adult-male")
    q, _ = _spinning(ch, 16, 30.0, 0.0, [0.0, 1.0, 0.0], v0=(0.0, 2.5, 1.8), g=-9.81)
    b = between_frames(ch, q, 30.0, [("flight", 0, 15)], substeps=8)
    assert b["flight_smooth_com_off_path"] < 1e-9
    C, s = smooth_com(ch, q, 8)
    assert C.shape == (15 * 8 + 1, 3) and s[8] == 1.0
    # a frame whose pose flips the arm: the frames' COM is refitted, the interpolant leaves it
    q2 = q.copy()
    k = ch.dof_index("r_forearm:rx")
    q2[7, k] += 1.5
    q2[8, k] += 1.5
    b2 = between_frames(ch, q2, 30.0, [("flight", 0, 15)], substeps=8)
    assert b2["flight_smooth_com_off_path"] > 1e-3
    assert b2["flights"][0]["frame_com_off_path"] < b2["flight_smooth_com_off_path"]


def test_the_flight_deviation_is_relative_above_two_and_absolute_below():
    ch = sm.preset("adult-male")
    fast, _ = _spinning(ch, 12, 30.0, np.radians(600.0), [0.0, 1.0, 0.0])
    slow, _ = _spinning(ch, 12, 30.0, np.radians(20.0), [0.0, 1.0, 0.0])
    for q in (fast, slow):
        q[6, ch.dof_index("r_forearm:rx")] += 0.3          # the same disturbance
        e = between_frames(ch, q, 30.0, [("flight", 0, 11)])["flights"][0]
        if e["angular_momentum_magnitude"] >= 2.0:
            assert e["angular_momentum_deviation_read"] == pytest.approx(e["angular_momentum_relative"])
        else:
            assert e["angular_momentum_deviation_read"] == pytest.approx(e["angular_momentum_deviation"])
    assert between_frames(ch, fast, 30.0, [])["flights"] == []


@pytest.mark.parametrize("bad", [0, -1, MAX_SUBSTEPS + 1, 2.5, True, "8", None])
def test_substeps_out_of_range_are_refused(bad):
    with pytest.raises(ValueError, match="substeps must be a whole number of samples per frame from 1 to 1000"):
        check_substeps(bad)
    with pytest.raises(ValueError, match="substeps"):
        smooth_com(sm.preset("child"), np.tile(sm.preset("child").default_q(), (4, 1)), bad)


def test_segment_rotation_rows_measure_the_angle_against_the_bound():
    """(cos th - cos m) / sin m per body and interval: zero at the bound, about m - th near it,
    negative past it; torch and CasADi alike."""
    from sketchmotion.problem.casadi_eval import casadi_problem_function
    ch = sm.preset("adult-male")
    m = np.radians(30.0)
    q = np.zeros((4, ch.n_dofs))
    for f, th in enumerate((0.0, m - 0.01, 2 * m - 0.01, 3 * m + 0.01)):      # turns m - 0.01, m, m + 0.02
        q[f] = ch.default_q()
        q[f, 3:7] = [np.cos(th / 2), 0.0, np.sin(th / 2), 0.0]
    term = SegmentRotation("segment_rotation", (0, 1, 2), (0, 5), (m, m))
    pb = Problem(ch, 30.0, q, *ch.dof_bounds(), inequalities=[term])
    g = evaluate(pb, torch.tensor(q), torch.zeros(0, dtype=torch.float64)).inequalities["segment_rotation"].numpy()
    g = g.reshape(3, 2)                                           # intervals x bodies
    turns = np.array([m - 0.01, m, m + 0.02])
    assert np.abs(g[:, 0] - (np.cos(turns) - np.cos(m)) / np.sin(m)).max() < 1e-12
    assert g[:, 0] == pytest.approx([0.01, 0.0, -0.02], abs=4e-4)      # about m - th radians
    assert np.abs(g[:, 0] - g[:, 1]).max() < 1e-12                 # body 5 turns with the root
    gc = np.asarray(casadi_problem_function(pb)(q.T, np.zeros(1))[1]).ravel()
    assert np.abs(gc - g.reshape(-1)).max() < 1e-12


def test_segment_speeds_by_body_and_segment_kind():
    from sketchmotion.problem.build import segment_rotation_term, segment_speeds
    ch = sm.preset("adult-male")
    s = segment_speeds(ch, {"hand": 30.0, "l_hand": 40.0, "default": 20.0})
    assert s[ch.body_index("l_hand")] == 40.0 and s[ch.body_index("r_hand")] == 30.0
    assert s[ch.body_index("thorax")] == 20.0
    only = segment_rotation_term(ch, 30.0, 10, {"hand": 30.0})
    assert only.bodies == (ch.body_index("l_hand"), ch.body_index("r_hand")) and only.intervals == tuple(range(9))
    assert only.max_angles == pytest.approx((1.0, 1.0))
    assert segment_rotation_term(ch, 30.0, 10, 1000.0).max_angles[0] == pytest.approx(np.radians(170.0))
    for bad, match in (({"wing": 3.0}, "'wing'"), (-1.0, "positive"), ({"hand": True}, "positive")):
        with pytest.raises(ValueError, match=match):
            segment_speeds(ch, bad)
    assert segment_rotation_term(ch, 30.0, 10, None) is None


PRESETS = ("adult-male", "adult-female", "child", "stiff-knee", "three-legged")


@pytest.mark.slow
@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("example", ["broad-jump", "twist-jumps"])
def test_the_examples_hold_their_physics_between_the_frames(example, preset):
    """Every shipped example on every preset, default options: the flight angular momentum read
    by central differences of the rigid bodies stays within 1% of its mean |L| (0.02 kg m^2/s
    where |L| < 2), the COM of the motion interpolated C2 (8 samples per frame) within 3 mm of
    the flight's ballistic path, segments turn at most 40 degrees per 1/30 s at the 99th
    percentile and never more than 90; the frame-level checks as strict as before."""
    from sketchmotion.solve.report import quality
    sol = sm.synthesize(example, character=preset, progress=False)
    assert sol.report.status == "converged", sol.report.message
    qual = sol.quality()
    assert_physical_between_frames(qual["between_frames"])
    # the frame-level checks (tests/test_solve.py's tolerances)
    assert qual["flight_com_acceleration_error"] <= 1e-3 and qual["flight_angular_momentum_drift"] <= 1e-4
    assert qual["contact_slide"] <= 1e-3 and qual["penetration"] <= 1e-3
    assert quality(sol.problem, sol.motion.q, 16)["between_frames"]["substeps"] == 16


def test_a_bounded_support_pushes_no_harder_than_its_bound():
    """``max_reaction`` (body weights, hard with weights['reaction'] = 0) bounds the push of each
    constrained stage's support, read here from the rigid bodies' COM by second differences
    at every frame: the broad jump lands at 6.9 body weights unbounded; bounded at 5 it
    converges at 5, and the touch-down's velocity kink shrinks, so the C2-interpolated COM
    stays nearer the ballistic path (1.69 mm unbounded, 1.18 bounded)."""
    from sketchmotion.kinematics.chunked import com_path
    from sketchmotion.kinematics.momentum import GRAVITY
    sol = sm.synthesize("broad-jump", progress=False, max_reaction=5.0, weights={"reaction": 0.0})
    assert sol.report.status == "converged", sol.report.message
    C = com_path(sol.problem.character, sol.motion.q)
    push = (C[2:] - 2 * C[1:-1] + C[:-2]) * sol.motion.fps ** 2 - GRAVITY
    weights = np.linalg.norm(push, axis=1) / -GRAVITY[1]
    assert weights.max() <= 5.0 * (1 + 1e-4) and weights.max() > 4.9         # held, and it binds
    assert sol.quality()["between_frames"]["flight_smooth_com_off_path"] < 1.4e-3


@pytest.mark.parametrize("bad", [0.0, -2.0, float("nan"), float("inf"), True, "5"])
def test_max_reaction_must_be_a_positive_number_of_body_weights(bad):
    with pytest.raises(ValueError, match="positive number of body weights"):
        build_problem(sm.load_sketch(example_path("broad-jump")), max_reaction=bad)
