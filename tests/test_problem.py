"""The spacetime problem as data: builder from the example sketches and the torch evaluator."""
import numpy as np
import pytest
import torch

from sketchmotion import load_sketch, preset
from sketchmotion.examples import example_names, example_path
from sketchmotion.kinematics import mass_displacement
from sketchmotion.motion import Keyframe as SketchKey, Sketch
from sketchmotion.problem import (ContactPoint, FlightAngularMomentum, FlightCOM, GroundClearance, Keyframe, Objective,
                                  Problem, build_problem, curve, evaluate, term_sizes)
from test_transitions_prior import FPS, ballistic_jump


def test_examples_are_sketch_files():
    assert {"broad-jump", "twist-jumps"} <= set(example_names())
    bj = load_sketch(example_path("broad-jump"))
    # as in the paper: only the root translation keyframed at takeoff, peak and landing
    assert [k.frame for k in bj.keyframes] == [25, 33, 41]
    assert not any(k.hard for k in bj.keyframes)          # the sketch guides; eq. 12 constrains physics
    assert all(set(k.values) == {"pelvis:tx", "pelvis:ty", "pelvis:tz"} for k in bj.keyframes)
    tj = load_sketch(example_path("twist-jumps"))
    q = tj.interpolate().q
    w = q[:, 3]
    assert np.degrees(2 * np.arccos(abs(w[-1]))) == pytest.approx(180, abs=1e-6)   # two 90-degree turns


def test_broad_jump_problem_structure():
    pb = build_problem(load_sketch(example_path("broad-jump")))
    assert [k for k, _, _ in pb.stages] == ["ground", "flight", "ground"]
    kinds = {type(t).__name__ for t in pb.equalities}
    assert {"ContactPoint", "FlightCOM", "FlightMomentum", "FlightAngularMomentum", "GroundMomentum"} <= kinds
    assert {type(o).__name__ for o in pb.objectives} >= {"Keyframe", "CurveShape", "MassDisplacement", "DofVelocity",
                                                         "SketchCloseness", "StaticBalance"}
    assert pb.n_params == 6 + 3 + 2 * (12 + 12)
    assert pb.n_variables == 60 * 51 + pb.n_params
    ev = evaluate(pb, torch.tensor(pb.q_sketch), torch.tensor(pb.initial_params))
    v = ev.max_violation()
    assert v["contact"] < 2e-6             # the sketch meets its own contacts (lifted onto y = 0)
    assert float(ev.objectives["keyframe:25"]) < 1e-12             # and its keyframes
    assert v["flight_com"] > 1e-3                                  # but it is not ballistic
    assert v["clearance"] < 1e-5


def _flight_problem(m, frames):
    pb = Problem(m.character, m.fps, m.q.copy(), *m.character.dof_bounds())
    pb.equalities.append(FlightCOM("flight_com:0", frames, pb.add_param("c", 6)))
    pb.equalities.append(FlightAngularMomentum("flight_angmom:0", frames, pb.add_param("L", 3)))
    return pb


def test_flight_terms_vanish_on_a_ballistic_motion():
    m = ballistic_jump()
    frames = tuple(range(16, 29))          # inside the 0.5 s flight (frames 15-29)
    pb = _flight_problem(m, frames)
    from sketchmotion.kinematics import center_of_mass
    c0 = center_of_mass(m.character, m.tensor())[16].numpy()
    v0 = np.array([0.0, 9.81 * 0.25 - 9.81 * 2 / FPS, 1.5])        # velocity two frames after takeoff (frame 14)
    params = torch.tensor(np.concatenate([c0, v0, np.zeros(3)]))
    ev = evaluate(pb, m.tensor(), params)
    assert ev.equalities["flight_com:0"].abs().max() < 1e-9
    assert ev.equalities["flight_angmom:0"].abs().max() < 1e-9
    wrong = params.clone()
    wrong[4] += 0.1                                                 # v0 off by 0.1 m/s
    assert evaluate(pb, m.tensor(), wrong).equalities["flight_com:0"].abs().max() > 0.03


def test_contact_keyframe_and_objective_terms():
    m = ballistic_jump()
    ch = m.character
    pb = Problem(ch, m.fps, m.q.copy(), *ch.dof_bounds())
    foot = ch.body_index("l_foot")
    heel = dict(ch.body("l_foot").sites)["l_heel"]
    hip_x = ch.body("l_thigh").offset[0]                           # the leg hangs straight below the hip
    pb.equalities.append(ContactPoint("contact:heel", foot, heel, (heel[0] + hip_x, 0.0, heel[2]),
                                      tuple(range(0, 15))))
    pb.equalities.append(Keyframe("keyframe:40", (40,), (2,), (0.75,)))
    pb.objectives += [Objective("md", "mass_displacement", 2.0), Objective("sk", "sketch", 1.0, dofs=(0, 1, 2))]
    q = m.tensor()
    ev = evaluate(pb, q, torch.zeros(0, dtype=torch.float64))
    assert ev.equalities["contact:heel"].abs().max() < 1e-9        # the standing heel is on the floor
    assert ev.equalities["keyframe:40"].abs().max() < 1e-12
    assert float(ev.objectives["md"]) == 0.0 and float(ev.objectives["sk"]) == 0.0   # the sketch itself
    # the mass displacement is the motion's from the sketch, frame by frame (section 7)
    moved = q.clone()
    moved[:, 1] -= 0.1                                             # 10 cm lower
    moved[:, ch.dof_index("l_shank:rx")] += 0.5                     # and a bent knee
    ev = evaluate(pb, moved, torch.zeros(0, dtype=torch.float64))
    md = mass_displacement(ch, moved, q).sum()
    assert float(md) > ch.total_mass * 0.01 * len(q)               # at least the drop of the whole body
    assert float(ev.objectives["md"]) == pytest.approx(2 * float(md), rel=1e-12)
    assert float(ev.objectives["sk"]) == pytest.approx(0.01 * len(q), rel=1e-12)
    q2 = q.clone().requires_grad_(True)
    evaluate(pb, q2 + 0.01, torch.zeros(0, dtype=torch.float64)).objective.backward()
    assert torch.isfinite(q2.grad).all() and q2.grad.abs().sum() > 0


def test_ground_curve_is_c1_with_the_given_end_slopes():
    p = torch.tensor([[0, 0, 0], [0, -80, 0], [0, 120, 0], [0, 50, 0]], dtype=torch.float64)
    m_in = torch.tensor([0, -716.1, 0], dtype=torch.float64)
    t = torch.linspace(0, 0.6, 601, dtype=torch.float64)
    S = curve(t, 0.0, 0.6, p, torch.zeros(3, dtype=torch.float64), m_in)
    np.testing.assert_allclose(S[0].numpy(), p[0].numpy(), atol=1e-12)
    np.testing.assert_allclose(S[-1].numpy(), p[3].numpy(), atol=1e-9)
    np.testing.assert_allclose(S[200].numpy(), p[1].numpy(), atol=1e-9)   # the knots at 1/3 and 2/3
    S2 = curve(t, 0.0, 0.6, p, torch.zeros(3, dtype=torch.float64), m_in, (0.0, 0.6, 0.93, 1.0))
    np.testing.assert_allclose(S2[360].numpy(), p[1].numpy(), atol=1e-9)  # knots anywhere inside
    dS = np.gradient(S[:, 1].numpy(), t.numpy(), edge_order=2)
    assert dS[-1] == pytest.approx(-716.1, rel=0.02) and abs(dS[0]) < 5
    jumps = np.abs(np.diff(dS))
    assert jumps.max() < 50                                        # no kink at the inner knots


def test_unknown_terms_are_refused():
    m = ballistic_jump()
    pb = Problem(m.character, m.fps, m.q.copy(), *m.character.dof_bounds())
    with pytest.raises(NotImplementedError, match="elegance"):
        Objective("x", "elegance", 1.0)
    pb.objectives.append(Objective("x", "sketch", 1.0, dofs=(0,)))
    assert float(evaluate(pb, m.tensor(), torch.zeros(0, dtype=torch.float64)).objective) == 0.0
    pb.inequalities.append(Keyframe("k", (0,), (0,), (0.0,)))      # an equality kind among the inequalities
    with pytest.raises(ValueError, match="an equality, listed among the inequality terms"):
        term_sizes(pb)


def test_cli_lists_examples(capsys):
    from sketchmotion.cli import main
    assert main(["examples"]) == 0
    out = capsys.readouterr().out
    assert "broad-jump" in out and "twist-jumps" in out and "pelvis:tx" in out


def one_foot_hop():
    """A two-footed jump onto the right foot, a hop on it, a two-footed landing: the left knee is
    keyed bent from the first flight to the second, so the left foot is lifted through the
    one-footed ground stage (frames 32-50)."""
    ch = preset("adult-male")
    y0 = ch.default_q()[1]
    keys = {f: {"pelvis:tx": 0.0, "pelvis:ty": y0 + dy, "pelvis:tz": z}
            for f, dy, z in ((20, 0.0, 0.0), (26, 0.3, 0.3), (32, 0.0, 0.6), (50, 0.0, 0.6), (55, 0.25, 0.85),
                             (61, 0.0, 1.1))}
    for f, knee in ((20, 0.0), (26, 1.4), (55, 1.4), (61, 0.0)):
        keys[f]["l_shank:rx"] = knee
    return Sketch(ch, 80, 30.0, tuple(SketchKey(f, v) for f, v in sorted(keys.items())), "hop",
                  ("l_foot", "l_toes", "r_foot", "r_toes"))


def test_a_foot_the_sketch_lifts_in_a_ground_stage_keeps_clear_of_the_floor():
    """The hop's left foot and toes get SWING_CLEARANCE on the one-footed stage's frames where the
    sketch holds them that high twice over, nowhere else; the right foot, and the examples'
    feet (always planted on the ground), get none."""
    from sketchmotion.problem.build import SWING_CLEARANCE
    pb = build_problem(one_foot_hop())
    assert [s[0] for s in pb.stages] == ["ground", "flight", "ground", "flight", "ground"]
    margin = {t.name: np.asarray(t.margin) for t in pb.inequalities if isinstance(t, GroundClearance)}
    for name in ("clearance:l_foot", "clearance:l_toes"):
        on = np.flatnonzero(margin[name])
        assert set(margin[name][on]) == {SWING_CLEARANCE} and 32 <= on[0] and on[-1] <= 50 and len(on) >= 15
    assert len(margin["clearance:r_foot"]) == 0 and len(margin["clearance:r_toes"]) == 0
    for name in ("broad-jump", "twist-jumps"):
        assert not any(t.margin for t in build_problem(load_sketch(example_path(name))).inequalities
                       if isinstance(t, GroundClearance))


@pytest.mark.parametrize("name", ["broad-jump", "twist-jumps", "one-foot hop", "twist-jumps, pressure",
                                  "twist-jumps, rotation"])
def test_torch_and_casadi_evaluate_the_same_problem(name):
    """At random points x, every residual, inequality (the hop's swing margins among them) and
    the objective agree to 1e-9; with weights['pressure'] the centre-of-pressure terms too, as
    objectives and as inequalities; with the segment-rotation bounds their rows too."""
    from dataclasses import replace

    from sketchmotion.problem import CenterOfPressure
    from sketchmotion.problem.casadi_eval import casadi_problem_function
    sk = one_foot_hop() if name == "one-foot hop" else load_sketch(example_path(name.split(",")[0]))
    rotation = {"segment_speed": 20.0} if "rotation" in name else {}
    weights = {"pressure": 10.0} if "pressure" in name else {"rotation": 0.0} if rotation else None
    pb = build_problem(sk, weights=weights, **rotation)
    if rotation:                       # the hard bound and the flights' spin rows
        assert [t.name for t in pb.inequalities if type(t).__name__ == "SegmentRotation"] == ["segment_rotation"]
        assert [t.name for t in pb.equalities if type(t).__name__ == "FlightSpin"] == ["flight_spin:1", "flight_spin:3"]
        hard = next(t for t in pb.inequalities if type(t).__name__ == "SegmentRotation")
        pb.objectives.append(replace(hard, name="segment_rotation:soft", weight=3.0))    # and the soft form
    if "pressure" in name:
        cops = [o for o in pb.objectives if isinstance(o, CenterOfPressure)]
        assert len(cops) == 3                                   # every ground stage
        pb.inequalities.append(replace(cops[1], name="pressure:hard"))
    F = casadi_problem_function(pb)
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = pb.q_sketch + rng.normal(scale=0.1, size=pb.q_sketch.shape)
        x = pb.initial_params + rng.normal(scale=1.0, size=pb.n_params)
        ev = evaluate(pb, torch.tensor(q), torch.tensor(x))
        eq_t = torch.cat(list(ev.equalities.values())).numpy()
        in_t = torch.cat(list(ev.inequalities.values())).numpy()
        eq_c, in_c, obj_c = (np.asarray(v).ravel() for v in F(q.T, x))
        scale = lambda a: max(np.abs(a).max(), 1e-12)  # noqa: E731
        assert eq_c.shape == eq_t.shape and in_c.shape == in_t.shape
        assert np.abs(eq_c - eq_t).max() / scale(eq_t) < 1e-9
        assert np.abs(in_c - in_t).max() / scale(in_t) < 1e-9
        assert abs(obj_c[0] - float(ev.objective)) / abs(float(ev.objective)) < 1e-9


def test_casadi_refuses_unknown_terms_by_name():
    from dataclasses import dataclass

    from sketchmotion.problem.casadi_eval import casadi_problem_function

    @dataclass(frozen=True)
    class Wobble:
        name: str
        frames: tuple = (0,)

    m = ballistic_jump()
    pb = Problem(m.character, m.fps, m.q.copy(), *m.character.dof_bounds())
    pb.equalities.append(Wobble("wobble:0"))
    with pytest.raises(NotImplementedError, match="Wobble"):
        casadi_problem_function(pb)
    with pytest.raises(NotImplementedError, match="Wobble"):
        evaluate(pb, m.tensor(), torch.zeros(0, dtype=torch.float64))


def test_quaternion_norm_and_row_scales():
    pb = build_problem(load_sketch(example_path("broad-jump")))
    q = torch.tensor(pb.q_sketch)
    ev = evaluate(pb, q, torch.tensor(pb.initial_params))
    assert ev.equalities["quaternion_norm"].shape == (60 * 8,)
    assert ev.equalities["quaternion_norm"].abs().max() < 1e-12        # the sketch's quaternions are unit
    q2 = q.clone()
    q2[5, 3:7] *= 1.1
    assert evaluate(pb, q2, torch.tensor(pb.initial_params)).equalities["quaternion_norm"].abs().max() == \
        pytest.approx(0.21, abs=1e-9)
    sizes = {k: v.numel() for k, v in ev.equalities.items()}
    assert sizes == pb.sizes(pb.equalities)                           # the layouts' row counts
    s = pb.units(pb.equalities)
    M = pb.character.total_mass
    off = 0
    for t in pb.equalities:
        block = s[off:off + sizes[t.name]]
        linear = t.name.startswith(("ground_linear", "flight_momentum")) or t.name.startswith("at_rest") and "linear" in t.name
        expect = M if linear else 0.1 * M if "angmom" in t.name or "angular" in t.name else 0.01 * M if "spin" in t.name \
            else 1.0
        assert np.all(block == expect), t.name
        off += sizes[t.name]


def test_ball_limit_rows_measure_the_rotation_angle_against_each_joints_range():
    """One row per limited ball joint and frame: (cos th - cos m) / sin m, zero at the joint's
    max_angle, about m - th radians near it, negative past it; joints allowed a half turn
    have no row."""
    from sketchmotion.rotations_numpy import quat_to_matrix
    pb = build_problem(load_sketch(example_path("broad-jump")))
    ch = pb.character
    (lim,) = [t for t in pb.inequalities if type(t).__name__ == "BallLimit"]
    cols, angles = ch.ball_limits()
    assert list(lim.cols) == list(cols) and all(a < np.pi for a in lim.max_angles)
    names = {s: b.name for b, s in zip(ch.bodies, ch.q_start[:-1])}
    assert {"abdomen", "thorax", "head", "l_thigh", "r_upper_arm"} <= {names[c] for c in cols}
    assert "pelvis" not in {names[c] for c in cols}                    # the free root has no limit
    j = [names[c] for c in cols].index("thorax")
    q = np.repeat(pb.q_sketch[:1], 3, axis=0)
    m = angles[j]
    for f, th in enumerate((m - 0.01, m, m + 0.01)):                  # about a skew axis
        axis = np.array([0.6, 0.0, 0.8])
        q[f, cols[j]:cols[j] + 4] = np.concatenate([[np.cos(th / 2)], np.sin(th / 2) * axis])
        R = quat_to_matrix(q[f, cols[j]:cols[j] + 4])
        assert np.degrees(np.arccos((np.trace(R) - 1) / 2)) == pytest.approx(np.degrees(th))
    sub = Problem(ch, pb.fps, q, pb.lower, pb.upper, inequalities=[lim])
    g = evaluate(sub, torch.tensor(q), torch.zeros(0, dtype=torch.float64)).inequalities["ball_limit"].numpy()
    g = g.reshape(3, len(cols))
    assert g[:, j] == pytest.approx([0.01, 0.0, -0.01], abs=2e-4)
    assert np.all(g[:, np.arange(len(cols)) != j] > 0)                 # the others sit at their zero pose


def test_the_curve_derivative_map_is_the_curves_time_derivative():
    """curve_basis(derivative=True) (the centre-of-pressure term's ground force and torque) is the
    time derivative of the curve it maps to, C1 across the inner knots; checked against central
    differences of the curve itself."""
    from sketchmotion.problem.terms import curve_basis
    rng = np.random.default_rng(11)
    knots, fr = rng.normal(size=(4, 3)), (0.0, 0.6, 0.93, 1.0)
    s_in, s_out = rng.normal(size=3), rng.normal(size=3)
    t = np.linspace(0.0, 0.8, 57)[1:-1]

    def S(tt, derivative=False):
        H, h_in, h_out = curve_basis(tt, 0.0, 0.8, fr, derivative=derivative)
        return H.T @ knots + h_in[:, None] * s_in + h_out[:, None] * s_out
    h = 1e-6
    np.testing.assert_allclose(S(t, True), (S(t + h) - S(t - h)) / (2 * h), rtol=0, atol=1e-6)
    np.testing.assert_allclose(S(np.array([0.0, 0.8]), True), np.stack([s_in, s_out]), atol=1e-12)   # the end slopes
