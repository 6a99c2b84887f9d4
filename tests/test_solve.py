"""The torch solver: exact sparse Jacobians, and the broad jump solved to the physical tolerances
(checked with the kinematics module, not the solver's bookkeeping)."""
import json

import numpy as np
import pytest
import torch

import sketchmotion as sm
from sketchmotion import SketchError, load_sketch
from sketchmotion.examples import example_path
from sketchmotion.kinematics import body_points, center_of_mass, motion_momentum
from sketchmotion.motion import Keyframe, Motion, Sketch
from sketchmotion.problem import ContactPoint, GroundClearance, GroundMomentum, build_problem, curve
from sketchmotion.solve import Residuals, SolveOptions, quality


def _short(weights=None, **kw):
    sk = load_sketch(example_path("broad-jump"))
    short = Sketch(sk.character, 12, sk.fps, (Keyframe(5, {"pelvis:ty": 0.9}),), parts=sk.parts)
    return build_problem(short, weights=weights, **kw)


@pytest.fixture(scope="module")
def short_problem():
    """The broad jump's problem cut to its first 12 frames (small enough for a dense Jacobian)."""
    return _short()


@pytest.mark.parametrize("chunk, pressure", [(64, False), (5, False), (64, True), (64, "rotation")])
def test_coloured_jacobian_equals_the_dense_one(short_problem, chunk, pressure, monkeypatch):
    """Coupled rows from the coloured products, separable ones (mass displacement, DOF velocity,
    sketch) from the per-frame derivatives; the Gauss-Newton products in one chunk or several.
    With weights['pressure'] the centre-of-pressure rows read both curves of their stage (one
    parameter block of 24 for the colours and the Gauss-Newton matrix); the segment-rotation
    rows read the bodies' rotations of two frames (their tangents from the joint axes)."""
    from sketchmotion.solve import linearization
    monkeypatch.setattr(linearization, "FRAME_CHUNK", chunk)
    if pressure == "rotation":
        short_problem = _short(segment_speed=5.0)                    # soft: among the objectives
        assert any(type(t).__name__ == "SegmentRotation" for t in short_problem.objectives)
    elif pressure:
        short_problem = _short({"pressure": 10.0})
        assert any(type(o).__name__ == "CenterOfPressure" for o in short_problem.objectives)
    R = Residuals(short_problem)
    rng = np.random.default_rng(3)
    z = R.join(short_problem.q_sketch + rng.normal(scale=0.05, size=short_problem.q_sketch.shape),
               short_problem.initial_params + rng.normal(size=short_problem.n_params))
    z = torch.as_tensor(R.space.start(z.numpy()))
    lin = R.jacobian(z)
    # in step coordinates: the dense Jacobian times the tangent map (rotation vectors for quaternions)
    dense = torch.autograd.functional.jacobian(R, z).numpy() @ R.space.P(z.numpy()).toarray()
    assert np.abs(lin.J.toarray() - dense).max() <= 1e-10 * np.abs(dense).max()
    assert np.abs(lin.values.numpy() - R(z).numpy()).max() == 0.0
    v = rng.normal(size=R.m)
    assert np.abs(lin.rmatvec(v) - dense.T @ v).max() <= 1e-10 * np.abs(dense.T @ v).max()
    V = np.stack([v, rng.normal(size=R.m)], 1)                  # several vectors in one product
    assert np.abs(lin.rmatvec(V) - dense.T @ V).max() <= 1e-10 * np.abs(dense.T @ V).max()
    # the per-kind violations the solver reads off the scaled rows are the evaluator's
    from sketchmotion.problem import evaluate
    ref_kinds = evaluate(short_problem, *R.split_z(z)).max_violation()
    kinds = R.max_violation(lin.values.numpy())
    assert kinds.keys() == ref_kinds.keys()
    assert all(abs(kinds[k] - ref_kinds[k]) <= 1e-12 * max(1.0, ref_kinds[k]) for k in kinds)
    w = rng.uniform(0.0, 2.0, size=R.m)
    Hs = lin.gauss_newton(w)
    H = Hs.toarray()
    ref = dense.T @ (w[:, None] * dense)
    assert np.abs(H - ref).max() <= 1e-10 * np.abs(ref).max()
    # the pattern is structural: rows weighted 0 (the projection's objective rows, inactive
    # inequalities) leave explicit zeros, so the sparse LDL keeps one symbolic analysis
    w0 = np.where(rng.random(R.m) < 0.5, 0.0, w)
    H0 = lin.gauss_newton(w0)
    assert np.array_equal(H0.indices, Hs.indices) and np.array_equal(H0.indptr, Hs.indptr)
    assert np.abs(H0.toarray() - dense.T @ (w0[:, None] * dense)).max() <= 1e-10 * np.abs(ref).max()
    # weights alike on every row of a frame (the objectives' 1 or 0) scale the frame products
    # instead of the factors: the same matrix
    w1 = np.where(np.arange(R.m) >= R.me + R.mi, 1.0, w)
    H1 = lin.gauss_newton(w1).toarray()
    assert np.abs(H1 - dense.T @ (w1[:, None] * dense)).max() <= 1e-10 * np.abs(ref).max()
    # weights changed on separable rows only (inequality rows joining the solver's model): the
    # previous matrix updated by their blocks, the same as built afresh
    sep_ineq = np.intersect1d(R._s_rows, np.arange(R.me, R.me + R.mi))
    assert len(sep_ineq)
    w2 = w1.copy()
    w2[sep_ineq[::2]] = 7.0
    H2 = lin._gauss_newton_update(w2, None)                        # what gauss_newton(w2) takes
    assert H2 is not None
    assert np.abs(H2.toarray() - dense.T @ (w2[:, None] * dense)).max() <= 1e-10 * np.abs(ref).max()
    w3 = w2.copy()
    w3[R._c_rows[0]] += 1.0                                         # a coupled row: built afresh
    assert lin._gauss_newton_update(w3, None) is None
    # J d, the transpose of rmatvec
    d = rng.normal(size=dense.shape[1])
    assert np.abs(lin.matvec(d) - dense @ d).max() <= 1e-10 * np.abs(dense @ d).max()


def _hop(**kw):
    """A 16-frame hop (ground 0-3, flight 4-12, ground 13-15): small enough for a dense Jacobian,
    with a flight's spin rows and, with ``segment_speed``, the segment-rotation rows."""
    sk = load_sketch(example_path("broad-jump"))
    y0 = sk.character.default_q()[1]
    hop = Sketch(sk.character, 16, sk.fps, (Keyframe(3, {"pelvis:tx": 0.0, "pelvis:ty": y0, "pelvis:tz": 0.0}),
                                            Keyframe(8, {"pelvis:tx": 0.0, "pelvis:ty": y0 + 0.12, "pelvis:tz": 0.15}),
                                            Keyframe(13, {"pelvis:tx": 0.0, "pelvis:ty": y0, "pelvis:tz": 0.3})),
                 parts=sk.parts)
    return build_problem(hop, **kw)


def test_the_flight_spin_and_rotation_rows_have_the_dense_jacobian():
    """The flight's spin rows read every body's rotation at three frames (their Jacobian from
    each body's derivatives along the world axes); the segment-rotation rows two (forward-mode
    products through the rotations): both equal the dense Jacobian, as rows and as the
    Gauss-Newton matrix, at a random point of a hop (the bound hard here; soft, its rows are
    among test_coloured_jacobian_equals_the_dense_one's)."""
    pb = _hop(segment_speed=6.0, weights={"rotation": 0.0})
    assert [t.name for t in pb.inequalities if type(t).__name__ == "SegmentRotation"] == ["segment_rotation"]
    assert [t.name for t in pb.equalities if type(t).__name__ == "FlightSpin"] == ["flight_spin:1"]
    R = Residuals(pb)
    rng = np.random.default_rng(11)
    z = R.join(pb.q_sketch + rng.normal(scale=0.2, size=pb.q_sketch.shape), pb.initial_params + rng.normal(size=pb.n_params))
    z = torch.as_tensor(R.space.start(z.numpy()))
    lin = R.jacobian(z)
    dense = torch.autograd.functional.jacobian(R, z, vectorize=True).numpy() @ R.space.P(z.numpy()).toarray()
    assert np.abs(lin.values.numpy() - R(z).numpy()).max() <= 1e-12 * np.abs(R(z).numpy()).max()
    assert np.abs(lin.J.toarray() - dense).max() <= 1e-10 * np.abs(dense).max()
    w = rng.uniform(0.0, 2.0, size=R.m)
    ref = dense.T @ (w[:, None] * dense)
    assert np.abs(lin.gauss_newton(w).toarray() - ref).max() <= 1e-10 * np.abs(ref).max()


def test_linearizing_at_an_evaluated_point_reuses_its_kinematics(short_problem):
    """The solver linearizes at the trial it has just evaluated: the Jacobian there takes that
    evaluation's transforms, mass points and separable rows, and equals a fresh one exactly."""
    rng = np.random.default_rng(5)
    R0 = Residuals(short_problem)
    z = torch.as_tensor(R0.space.start(R0.join(short_problem.q_sketch + rng.normal(scale=0.05, size=short_problem.q_sketch.shape),
                                                short_problem.initial_params).numpy()))
    fresh = R0.jacobian(z)
    R1 = Residuals(short_problem)
    v = R1(z)
    assert R1._evaluated(z) is not None and R1._evaluated(z + 1e-9) is None
    lin = R1.jacobian(z)
    assert torch.equal(lin.values, fresh.values) and torch.equal(lin.values, v)
    assert torch.equal(lin.JV, fresh.JV)
    assert all(torch.equal(a[2], b[2]) for a, b in zip(lin.separable, fresh.separable))


@pytest.fixture(scope="module")
def broad_jump():
    return sm.synthesize("broad-jump", progress=False)


@pytest.fixture(scope="module")
def twist_jumps():
    return sm.synthesize("twist-jumps", progress=False)


@pytest.mark.parametrize("example", ["broad_jump", "twist_jumps"])
def test_the_examples_meet_the_physical_tolerances(example, request):
    """The physical tolerances on both examples, measured by the kinematics module on the solver's
    output: contacts within 1 mm, every flight's COM second differences equal to g within 1e-3
    m/s^2 and its angular momentum constant to 1e-4 relative (or absolute when tiny), joint
    limits, no penetration beyond 1 mm."""
    sol = request.getfixturevalue(example)
    assert sol.report.status == "converged"
    assert sol.report.projections[-1]["ended"] == "target"       # the final projection reached its tolerance
    pb, q = sol.problem, sol.motion.q
    ch = pb.character
    qt = torch.tensor(q)
    # positional constraints: every contact point stays where it was planted (<= 1 mm)
    worst = 0.0
    for t in pb.equalities:
        if isinstance(t, ContactPoint):
            x = body_points(ch, qt[list(t.frames)], t.body, [t.local])[:, 0].numpy()
            worst = max(worst, float(np.linalg.norm(x - np.asarray(t.world), axis=1).max()))
    assert worst <= 1e-3
    # flight: COM acceleration (second differences) equals g, angular momentum is constant
    mom = motion_momentum(ch, qt, pb.fps)
    C, L = mom.com.numpy(), mom.angular.numpy()
    flights = [s for s in pb.stages if s[0] == "flight"]
    assert len(flights) == (1 if example == "broad_jump" else 2)
    for _, a, b in flights:
        acc = (C[a + 2:b + 1] - 2 * C[a + 1:b] + C[a:b - 1]) * pb.fps ** 2
        assert np.abs(acc - [0.0, -9.81, 0.0]).max() <= 1e-3
        Lf = L[a:b + 1]
        drift = np.linalg.norm(Lf - Lf.mean(axis=0), axis=1).max()
        assert drift <= max(1e-4 * np.linalg.norm(Lf.mean(axis=0)), 1e-4)
    # joint limits (Euler angles as bounds, ball joints' rotation angles within max_angle) and
    # ground penetration
    assert np.all(q >= pb.lower - 1e-12) and np.all(q <= pb.upper + 1e-12)
    cols, max_angles = ch.ball_limits()
    u = q[:, cols[:, None] + np.arange(4)]
    angle = 2 * np.arccos(np.clip(np.abs(u[..., 0]) / np.linalg.norm(u, axis=-1), 0, 1))
    assert len(cols) == 7 and np.all(angle <= max_angles + 1e-6)
    for t in pb.inequalities:
        if isinstance(t, GroundClearance):
            y = body_points(ch, qt, t.body, t.points)[..., 1].numpy()
            assert y.min() >= -1e-3
    # the quality block of report.json says the same
    qual = sol.quality()
    assert qual["flight_com_acceleration_error"] <= 1e-3 and qual["penetration"] <= 1e-3
    assert qual["joint_limit_excess"] <= 1e-6
    assert not sol.report.violated


def test_the_synthesized_motion_detects_as_the_sketchs_stages_with_a_free_fall(broad_jump):
    """Detection run again on the result: the sketch's stages (the solve keeps its contacts),
    and the flight's COM now falls at g where the sketch's drawn arc fell at -9.0 m/s^2."""
    from sketchmotion.detect import detect
    sketch = detect(Motion(broad_jump.problem.character, broad_jump.problem.q_sketch, broad_jump.problem.fps),
                    ground=0.0)
    again = detect(broad_jump.motion, ground=0.0)
    assert [(s.kind, s.first, s.last) for s in again.stages] == [(s.kind, s.first, s.last) for s in sketch.stages]
    assert again.stages[1].fall == pytest.approx(-9.81, abs=1e-3)
    assert sketch.stages[1].fall == pytest.approx(-9.0, abs=0.05)


def test_broad_jump_is_not_the_sketch(broad_jump):
    sol = broad_jump
    qs = sol.problem.q_sketch
    # the sketch's pelvis flies a PCHIP arc; the solution's COM flies a parabola and the body moves
    joints = slice(sol.problem.character.q_start[1], None)
    assert np.abs(sol.motion.q[:, joints] - qs[:, joints]).max() > np.radians(20)
    before = quality(sol.problem, qs)["flight_com_acceleration_error"]
    assert before > 0.5 and sol.quality()["flight_com_acceleration_error"] <= 1e-3   # m/s^2


def test_broad_jump_crouches_and_follows_the_momentum_pattern(broad_jump):
    """Not the sketch: the legs flex before takeoff and on landing (the sketch's are straight), and
    the ground-stage angular momentum follows figure 6's pattern with p2 below p1."""
    sol = broad_jump
    pb, q, qs = sol.problem, sol.motion.q, sol.problem.q_sketch
    ch = pb.character
    (_, a0, b0), (_, a1, b1), (_, a2, b2) = pb.stages
    for side in ("l", "r"):
        knee = ch.dof_index(f"{side}_shank:rx")
        before = np.degrees(q[a0:b0 + 1, knee].max() - qs[a0:b0 + 1, knee].max())
        after = np.degrees(q[a2:b2 + 1, knee].max() - qs[a2:b2 + 1, knee].max())
        assert before >= 20 and after >= 20, (side, before, after)
    # the takeoff stage's angular-momentum knots, sagittal (x) component: the storing dip p2
    # lies well below p1 (measured 3.3 kg m^2/s below). The shape's other conditions are soft
    # and cost little: the penalty on this curve stays under 0.1 (0.04). (Since the motion
    # begins standing (weights['rest']), p2 ends 0.5 above p4 = -3.8 where figure 6 has it on
    # the other side of p4 from p3; with free ends it begins squatting and p2 = -5.0 is.)
    off, _ = pb.params["ground0.angular"]
    p1, p2, p3, p4 = sol.params[off:off + 12].reshape(4, 3)
    assert p2[0] <= p1[0] - 1.0
    assert sol.report.objective_terms["curve_shape:0:angular"] < 0.1


def test_the_com_moves_as_the_ground_momentum_curves_say(broad_jump):
    """On every interval of a ground stage the COM's displacement (kinematics module) times
    M fps is the stage's curve at the interval's middle: the momentum the problem constrains is
    the one the body has. Per-frame central differences left an every-other-frame zigzag beside
    it (at the broad jump's touch-down 4.6 cm off the chord, 86 m/s^2 for one frame)."""
    sol = broad_jump
    pb = sol.problem
    M = pb.character.total_mass
    C = center_of_mass(pb.character, torch.tensor(sol.motion.q)).numpy()
    curves = [t for t in pb.equalities if isinstance(t, GroundMomentum) and t.quantity == "linear"]
    assert len(curves) == 2
    for t in curves:
        f = np.asarray(t.intervals)
        off, _ = pb.params[t.param]
        mid = (f + 0.5) / pb.fps
        S = curve(mid, mid[0], mid[-1], torch.tensor(sol.params[off:off + 12]).reshape(4, 3),
                  torch.tensor(t.slope_in), torch.tensor(t.slope_out), t.knots).numpy()
        assert np.abs(M * pb.fps * (C[f + 1] - C[f]) - S).max() <= 1e-6 * M       # kg m/s


def test_the_broad_jump_starts_and_ends_at_rest(broad_jump):
    """The sketch stands before the takeoff and after the landing, so the motion begins and ends
    at rest (CurveEnd terms; before them the solve began with the COM moving at 0.27 m/s and an
    angular momentum of 6.3 kg m^2/s): both end intervals have no momentum, by the kinematics."""
    from sketchmotion.kinematics import motion_interval_momentum
    pb = broad_jump.problem
    m = motion_interval_momentum(pb.character, torch.tensor(broad_jump.motion.q), pb.fps)
    for i in (0, -1):
        assert np.abs(m.com_velocity.numpy()[i]).max() < 1e-6                       # m/s
        assert np.abs(m.angular.numpy()[i]).max() < 1e-5                            # kg m^2/s


def test_the_jacobian_does_not_wake_torch_dynamo():
    """The solver's forward-mode products stay clear of the torch ops whose functorch rules are
    Python references (torch.linalg.cross, a float times a dual): their first call imports
    torch._dynamo and sympy, about 800 modules, a second of every process's first synthesis."""
    import subprocess
    import sys
    code = ("import sys; from sketchmotion import load_sketch; from sketchmotion.examples import example_path; "
            "from sketchmotion.problem import build_problem; from sketchmotion.problem.initial import crouch_start; "
            "from sketchmotion.solve import Residuals; pb = build_problem(load_sketch(example_path('broad-jump'))); "
            "R = Residuals(pb); R.jacobian(R.space.start(R.join(*pb.start_point(crouch_start(pb))).numpy())); "
            "print('torch._dynamo' in sys.modules, 'sympy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]


def test_rest_poses_begin_and_end_the_broad_jump_standing(broad_jump):
    """weights['rest'] (default 3; the CLI's --free-ends sets 0): the joints take the sketch's
    pose at the first and last frame, so the jump begins and ends standing. Without them the
    mass displacement from the sketch's poses (section 7) keeps the ends near standing too, the
    landing less settled. (With the mass displacement measured between consecutive frames,
    before, nothing picked a pose to stand in: free ends began squatting, COM at 65%, knees 71
    deg.) Measured: COM at 98% / 99% of the standing (zero-pose) height, knees 2 / 2 deg; free
    ends 100% / 99%, knees 2 / 18 deg; the physics holds either way."""
    from sketchmotion.transitions import leg_flexion

    def ends(sol):
        ch = sol.problem.character
        stand = center_of_mass(ch, torch.as_tensor(ch.default_q()[None])).numpy()[0, 1]
        y = center_of_mass(ch, sol.motion.tensor()).numpy()[:, 1] / stand
        knee, _ = leg_flexion(ch, sol.motion.q)
        return y[0], y[-1], knee[0], knee[-1]
    sol = broad_jump
    y0, y1, k0, k1 = ends(sol)
    assert sol.report.status == "converged" and y0 >= 0.95 and y1 >= 0.95 and k0 < 5 and k1 < 5, ends(sol)
    assert {"rest:0", "rest:59"} <= set(sol.report.objective_terms)
    free = sm.synthesize("broad-jump", weights={"rest": 0.0}, progress=False)
    assert not {"rest:0", "rest:59"} & set(free.report.objective_terms)
    y0, y1, k0f, k1f = ends(free)
    assert y0 >= 0.95 and y1 >= 0.95 and k1f > k1 + 5, ends(free)
    for s in (sol, free):
        q = s.quality()
        assert q["flight_com_acceleration_error"] <= 1e-3 and q["penetration"] <= 1e-3


def test_the_prior_crouches_deeper_and_extends_at_takeoff_where_the_heuristic_stays_bent(broad_jump):
    """Section 5's point: with the prior's transition poses (the default) the broad jump crouches
    deeper than with the crouched start alone (the heuristic) and goes from there to the
    extended hips of a real takeoff (the DeepMimic jump the seed holds: knee / hip 32 / 7 deg at
    its takeoff frame; CMU's and SFU's standing jumps 39 / 14 and 21 / 16 on average), where the
    heuristic leaves the hips bent; both crouches lead with the knees, the trunk inclined like
    real jumpers' (17-37 deg from the vertical at the deepest knee). Angles from joint positions
    (:func:`~sketchmotion.transitions.leg_flexion`). Measured (DOF velocity weight 0.5): deepest
    knee / hip 95 / 107 deg, lowest COM 0.69 of standing, takeoff 28 / 5; heuristic 90 / 90,
    0.75, 36 / 29 (at weight 0.1: 97 / 106, 0.68, 28 / 4 against 90 / 84, 0.76, 37 / 36: the
    smoother motion narrows the heuristic's gap at takeoff)."""
    from sketchmotion.transitions import leg_flexion
    heuristic = sm.synthesize("broad-jump", use_prior=False, progress=False)
    ch = broad_jump.problem.character
    (_, a0, b0) = broad_jump.problem.stages[0]
    stand = float(center_of_mass(ch, torch.as_tensor(ch.default_q()[None])).numpy()[0, 1])
    (kp, hp), (kh, hh) = leg_flexion(ch, broad_jump.motion.q), leg_flexion(ch, heuristic.motion.q)
    low = lambda sol: center_of_mass(ch, sol.motion.tensor()).numpy()[a0:b0 + 1, 1].min() / stand  # noqa: E731
    assert kp[a0:b0 + 1].max() >= 80                                         # a deep crouch with the prior,
    assert kp[a0:b0 + 1].max() >= kh[a0:b0 + 1].max() + 4                   # deeper than without: the knees
    assert low(broad_jump) <= low(heuristic) - 0.05                           # and the COM
    assert kp[b0] <= 40 and hp[b0] <= 15                                      # extended at takeoff
    assert hh[b0] >= 25 and hh[b0] >= hp[b0] + 20                              # the hips bent without it
    for (k, h) in ((kp, hp), (kh, hh)):                                       # no fold onto the thighs
        assert h[a0:b0 + 1].max() <= 1.15 * k[a0:b0 + 1].max()
    assert broad_jump.report.prior_examples and not heuristic.report.prior_examples


def test_report_json_has_the_documented_fields(broad_jump, tmp_path):
    path = broad_jump.save_report(tmp_path / "report.json")
    doc = json.loads(path.read_text())
    for key in ("frames", "fps", "dofs", "variables", "constraints", "stages", "solve_seconds", "iterations",
                "status", "objective", "objective_terms", "max_violation", "flight_com_acceleration_error",
                "flight_angular_momentum_drift", "contact_slide", "penetration", "pressure_outside_support"):
        assert key in doc, key
    assert doc["frames"] == 60 and doc["dofs"] == 51 and doc["character"] == "adult-male"
    assert [s["kind"] for s in doc["stages"]] == ["ground", "flight", "ground"]
    assert doc["constraints"]["equality_rows"] > 1000
    (used,) = doc["prior_examples"]                     # one transition, suggested by the seed prior
    assert used["takeoff"] == 25 and used["landing"] == 41 and len(used["examples"]) == 3


def test_a_sketch_without_ground_contact_is_refused():
    ch = sm.preset("adult-male")
    sk = Sketch(ch, 20, 30, (Keyframe(0, {"pelvis:ty": 3.0}), Keyframe(19, {"pelvis:ty": 3.2})))
    with pytest.raises(SketchError, match="no contact with the ground"):
        sm.synthesize(sk, progress=False, prior=None)


def test_contradictory_hard_keyframe_is_reported_infeasible():
    """The pelvis pinned 1.7 m up at the peak of a 0.5 s flight (whose parabola rises 0.27 m): a report
    that names the terms in conflict, not a silent garbage motion."""
    sk = load_sketch(example_path("broad-jump"))
    keys = (sk.keyframes[0], Keyframe(33, {"pelvis:ty": 1.7}, hard=True), sk.keyframes[2])
    bad = Sketch(sk.character, sk.n_frames, sk.fps, keys, parts=sk.parts)
    sol = sm.synthesize(bad, progress=False, prior=None, options=SolveOptions(max_iterations=3, restoration_steps=8))
    assert sol.report.status == "infeasible"
    assert {"keyframe", "flight_com"} & set(sol.report.violated)
    assert "keyframe" in sol.report.message or "flight_com" in sol.report.message


def test_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="backend"):
        sm.synthesize("broad-jump", backend="snopt", progress=False, prior=None)


@pytest.mark.parametrize("kw, error, match", [
    ({"weights": {"skecth": 1.0}}, ValueError, "unknown objective weight 'skecth'"),
    ({"weights": {"sketch": -1.0}}, ValueError, "'sketch' must be a finite number >= 0"),
    ({"weights": {"transition": float("nan")}}, ValueError, "'transition' must be a finite number"),
    ({"prior": "no-such-store.sqlite"}, ValueError, "no such store file"),
    ({"prior": object()}, TypeError, "prior must be a PosePrior"),
    ({"options": {"max_iterations": 3}}, TypeError, "must be SolveOptions, got dict"),
    ({"options": SolveOptions(), "backend": "casadi"}, TypeError, "must be IpoptOptions, got SolveOptions"),
])
def test_bad_synthesis_arguments_are_refused_before_any_work(kw, error, match, tmp_path, monkeypatch):
    """A misspelt or negative weight (it used to be ignored, or to make the objective
    unbounded), a prior that is neither a PosePrior nor a store file, options of the wrong kind
    (a dict reached the solver as an AttributeError): each a clear error, and no file written."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(error, match=match):
        sm.synthesize("broad-jump", progress=False, **kw)
    assert not any(tmp_path.iterdir())


def test_callback_stops_and_ctrl_c_returns_the_last_iterate(short_problem):
    from sketchmotion.solve import solve_torch
    seen = []
    q, _, rep, _ = solve_torch(short_problem, options=SolveOptions(progress=False, callback=lambda i: seen.append(i)
                                                                   or len(seen) >= 2))
    assert rep.status == "stopped" and rep.iterations == 2 and len(rep.history) == 2
    assert {"objective", "violation", "mu", "seconds"} <= set(seen[0])

    def interrupt(info):
        raise KeyboardInterrupt
    q, _, rep, _ = solve_torch(short_problem, options=SolveOptions(progress=False, callback=interrupt))
    assert rep.status == "interrupted" and "Ctrl-C" in rep.message
    assert q.shape == short_problem.q_sketch.shape and np.all(np.isfinite(q))


def test_blas_runs_one_thread_during_the_solve_and_is_restored(short_problem):
    """numpy's and scipy's BLAS pools fight torch's OpenMP workers when they alternate every
    few milliseconds (broad jump 9.0-9.6 s with both at two threads, 5.2-6.2 s with BLAS at one):
    the solve holds BLAS at one thread and gives the caller's setting back."""
    from threadpoolctl import threadpool_info
    from sketchmotion.solve import solve_torch
    blas = lambda: {i["filepath"]: i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}  # noqa
    before, inside = blas(), []
    solve_torch(short_problem, options=SolveOptions(progress=False, callback=lambda i: inside.append(blas()) or True))
    assert inside and all(n == 1 for n in inside[0].values())
    assert blas() == before


def test_cli_synthesize_writes_the_files(tmp_path, capsys):
    from sketchmotion.cli import main
    from sketchmotion.io import load_bvh
    sk = load_sketch(example_path("broad-jump"))
    Sketch(sk.character, 12, sk.fps, (Keyframe(5, {"pelvis:ty": 0.85}),), "crouch", sk.parts).save(tmp_path / "s.json")
    out = tmp_path / "out"
    assert main(["synthesize", str(tmp_path / "s.json"), "-o", str(out), "--no-prior", "--quiet"]) == 0
    doc = json.loads((out / "report.json").read_text())
    assert doc["frames"] == 12 and doc["max_violation"]["contact"] < 1e-5
    assert (out / "momentum.png").stat().st_size > 10_000
    assert (out / "poses.png").read_bytes().startswith(b"\x89PNG")        # the sketch above the result
    clip = load_bvh(out / "motion.bvh", character=sk.character)
    assert clip.motion.n_frames == 12
    assert main(["synthesize", str(tmp_path / "missing.json"), "-o", str(out)]) == 2
    assert "neither a sketch file nor an example" in capsys.readouterr().err
    # --weight NAME=VALUE reaches the problem; a misspelt, malformed or negative one is refused
    # before anything is written
    weighted = tmp_path / "weighted"
    assert main(["synthesize", str(tmp_path / "s.json"), "-o", str(weighted), "--no-prior", "--quiet",
                 "--weight", "pressure=10", "--weight", "rest=0"]) == 0
    terms = json.loads((weighted / "report.json").read_text())["objective_terms"]
    assert "pressure:0" in terms and "rest:0" not in terms
    for bad, said in (("presure=10", "unknown objective weight 'presure'"), ("pressure", "give NAME=NUMBER"),
                      ("pressure=-1", "must be a finite number >= 0")):
        assert main(["synthesize", str(tmp_path / "s.json"), "-o", str(tmp_path / "never"), "--weight", bad]) == 2
        assert said in capsys.readouterr().err and not (tmp_path / "never").exists()


def test_a_sketch_moves_to_another_character_by_its_stance():
    """The root's translation keys scale by the ratio of the standing root heights, every other
    key (the twist jumps' pelvis turns, hard or soft) stays; the same character gets its keys back."""
    from sketchmotion.retarget import retarget_sketch
    child = sm.preset("child")
    for name in ("broad-jump", "twist-jumps"):
        sk = load_sketch(example_path(name))
        assert retarget_sketch(sk, sk.character).keyframes == sk.keyframes
        out = retarget_sketch(sk, child)
        s = child.default_q()[1] / sk.character.default_q()[1]
        assert out.character is child and 0.6 < s < 0.65 and len(out.keyframes) == len(sk.keyframes)
        for a, b in zip(sk.keyframes, out.keyframes):
            assert (a.frame, a.hard, set(a.values)) == (b.frame, b.hard, set(b.values))
            for n, v in a.values.items():
                if n in ("pelvis:tx", "pelvis:ty", "pelvis:tz"):
                    assert b.values[n] == pytest.approx(s * v, abs=1e-12)
                else:
                    np.testing.assert_array_equal(b.values[n], v)
    knee = Sketch(sm.preset("adult-male"), 10, 30.0, (Keyframe(3, {"l_shank:rx": 0.5}),), "bend")
    with pytest.raises(SketchError, match="'bend' for character 'stiff-knee'.*l_shank:rx"):
        retarget_sketch(knee, sm.preset("stiff-knee"))


def test_the_adult_sketch_given_to_the_child_stands_on_the_floor(tmp_path, capsys):
    """The broad jump's sketch (keyed for the adult) synthesized for the child, by name as the
    CLI passes it: its feet are held on the floor (unscaled, they were 35 cm above it and the
    sketch had no contact) and the motion meets the physical tolerances."""
    sol = sm.synthesize("broad-jump", character="child", progress=False)
    assert sol.motion.character.name == "child" and sol.report_dict()["character"] == "child"
    assert sol.report.status == "converged"
    heights = [t.world[1] for t in sol.problem.equalities if isinstance(t, ContactPoint)]
    assert heights and max(abs(h) for h in heights) < 1e-6
    q = sol.quality()
    assert sol.report.status in ("converged", "max_iterations") and not sol.report.violated
    assert q["flight_com_acceleration_error"] < 1e-3 and q["penetration"] < 1e-3 and q["contact_slide"] < 1e-3
    from sketchmotion.cli import main
    out = tmp_path / "female"
    assert main(["synthesize", "broad-jump", "-o", str(out), "--character", "adult-female", "--no-prior",
                 "--quiet"]) == 0
    assert json.loads((out / "report.json").read_text())["character"] == "adult-female"


def test_refused_trials_remodelled_with_the_limits_they_activate():
    """The child's broad jump with free ends (no rest poses): trials refused for inequality rows
    (mostly the spine's ball limits) that their steps carried across their bounds are solved
    again with those rows in the model (remodel=True) instead of being damped; the remodelled
    solve ends lower. Measured: 44 steps to objective 11.20 against 47 to 12.54 damped. (With
    the mass displacement between consecutive frames, before, the damped solve crawled along
    the limits to the 60-step cap at 21.90 while the remodelled one converged to 7.02.)"""
    kw = dict(character="child", progress=False, weights={"rest": 0.0})
    remodelled = sm.synthesize("broad-jump", **kw)
    damped = sm.synthesize("broad-jump", options=SolveOptions(remodel=False), **kw)
    assert remodelled.report.status == "converged"
    assert remodelled.report.objective < 0.95 * damped.report.objective
    for sol in (remodelled, damped):
        assert not sol.report.violated and sol.quality()["flight_com_acceleration_error"] <= 1e-3


def test_an_infeasible_remodelled_solve_falls_back_on_damped_trials(monkeypatch):
    """Where the remodelled continuation ends infeasible (the stiff-knee adult's broad jump with
    the prior), the torch backend solves again with damped trials and keeps that result when it
    is feasible, saying so in the report. Here the first solve is made to report infeasible."""
    import sketchmotion.solve.torch_solver as torch_solver
    calls = []
    real = torch_solver._solve_torch

    def solve(pb, q0, p0, opt, multipliers):
        calls.append(opt.remodel)
        first = len(calls) == 1                     # (kept short: its result is thrown away)
        q, p, rep, st = real(pb, q0, p0, replace(opt, max_iterations=3) if first else opt, multipliers)
        if first:
            rep.status = "infeasible"
        return q, p, rep, st
    from dataclasses import replace
    monkeypatch.setattr(torch_solver, "_solve_torch", solve)
    sol = sm.synthesize("broad-jump", progress=False)
    assert calls == [True, False]
    assert sol.report.status == "converged" and not sol.report.violated
    assert sol.report.message.startswith("the remodelled solve ended infeasible; solved again with damped trials")


def test_warm_start_after_changing_one_keyframe(broad_jump):
    """The peak keyframe 3 cm higher, re-solved from the previous solution: feasible again, in a
    few steps, and in the previous motion's basin (an animator's edit should not jump to another
    motion): the objective moves by the edit's cost only. (Measured: 23.74 -> 23.97, the soft
    key's 3 cm; solved afresh, the edited sketch lands in another basin at 21.40, as before the
    remodelled trials a cold solve did the other way round, 40.24 against 32.31.)"""
    sk = load_sketch(example_path("broad-jump"))
    keys = list(sk.keyframes)
    v = dict(keys[1].values)
    v["pelvis:ty"] += 0.03
    keys[1] = Keyframe(keys[1].frame, v)
    changed = Sketch(sk.character, sk.n_frames, sk.fps, tuple(keys), sk.name, sk.parts)
    sol = sm.synthesize(changed, warm_start=broad_jump, progress=False)
    assert not sol.report.violated and sol.report.iterations <= 5
    assert sol.quality()["flight_com_acceleration_error"] <= 1e-3
    assert abs(sol.report.objective - broad_jump.report.objective) <= 0.02 * broad_jump.report.objective
    assert np.abs(sol.motion.q - broad_jump.motion.q).max() < 0.1            # rad / m: the same motion, edited
    with pytest.raises(ValueError, match="different problem"):
        sm.synthesize(Sketch(sk.character, 50, sk.fps, sk.keyframes[:1], parts=sk.parts),
                      warm_start=broad_jump, progress=False, prior=None)


def test_the_start_takes_the_transition_poses_at_their_frames():
    """A transition pose's joints are the start's at its frame, blended into 0.1 s (3 frames at
    30 fps) on either side; the root and the frames beyond are the crouched start's."""
    from sketchmotion.problem.initial import crouch_start
    sk = load_sketch(example_path("broad-jump"))
    plain = build_problem(sk)
    ch = plain.character
    knee = ch.dof_index("l_shank:rx")
    pose = plain.q_sketch[25].copy()
    pose[knee] += 0.5
    q0, q = crouch_start(plain), crouch_start(build_problem(sk, transition_poses={25: pose}))
    assert q[25, knee] == pytest.approx(pose[knee], abs=1e-12)
    assert q[24, knee] == pytest.approx(0.25 * q0[24, knee] + 0.75 * pose[knee], abs=1e-12)
    np.testing.assert_allclose(q[[21, 29]], q0[[21, 29]], atol=1e-12)
    np.testing.assert_allclose(q[:, :7], q0[:, :7], atol=1e-12)


def test_crouched_start_flexes_every_leg_and_lowers_the_root():
    """The start's countermovement: at the takeoff stage's storing knot (figure 6's p2) the hips,
    knees and ankles are flexed by the full bump and the root sinks; far from it nothing moves.
    The three-legged creature's middle leg crouches like the other two."""
    from sketchmotion.problem.initial import ANKLE, HIP, KNEE, crouch_start
    pb = build_problem(load_sketch(example_path("broad-jump")))
    q = crouch_start(pb)
    qs = pb.q_sketch
    ch = pb.character
    (_, a0, b0) = pb.stages[0]
    dip = a0 + round(0.6 * (b0 - a0))
    for side in ("l", "r"):
        assert q[dip, ch.dof_index(f"{side}_shank:rx")] - qs[dip, ch.dof_index(f"{side}_shank:rx")] == \
            pytest.approx(KNEE, abs=np.radians(3))
        assert q[dip, ch.dof_index(f"{side}_foot:rx")] - qs[dip, ch.dof_index(f"{side}_foot:rx")] == \
            pytest.approx(ANKLE, abs=np.radians(3))
    i = ch.q_start[ch.body_index("l_thigh")]
    assert 2 * np.arcsin(-q[dip, i + 1]) == pytest.approx(HIP, abs=np.radians(3))
    assert qs[dip, 1] - q[dip, 1] > 0.1                                # the root sinks
    np.testing.assert_array_equal(q[:3], qs[:3])                      # standing at the start
    tri = sm.preset("three-legged")
    y0 = tri.default_q()[1]
    jump = (Keyframe(25, {"pelvis:ty": y0, "pelvis:tz": 0.0}), Keyframe(33, {"pelvis:ty": y0 + 0.3, "pelvis:tz": 0.6}),
            Keyframe(41, {"pelvis:ty": y0, "pelvis:tz": 1.2}))
    pb3 = build_problem(Sketch(tri, 60, 30, jump))
    assert [k for k, _, _ in pb3.stages] == ["ground", "flight", "ground"]
    q3 = crouch_start(pb3)
    knees = [tri.dof_index(f"{p}_shank:rx") for p in "lrm"]
    assert np.all(np.abs(q3 - pb3.q_sketch)[:, knees].max(axis=0) > np.radians(30))


def test_straight_steps_reach_the_tolerances(short_problem):
    """Without geodesic acceleration (the default bends the steps) the solve still ends
    feasible: the bent steps are an option of ordinary Levenberg-Marquardt trials."""
    from sketchmotion.solve import solve_torch
    q, params, rep, _ = solve_torch(short_problem, options=SolveOptions(progress=False, geodesic=False))
    assert rep.status in ("converged", "max_iterations") and not rep.violated
    assert rep.projections[-1]["ended"] == "target"


def test_the_refusal_factor_is_an_option_of_the_trials():
    """A refused trial damps the next by ``refusal_factor``: another factor takes other steps
    and still ends feasible; a factor that would not damp more is refused where it is given.
    (The broad jump with damped trials: the 12-frame cut of it no longer refuses any.)"""
    runs = [sm.synthesize("broad-jump", progress=False,
                          options=SolveOptions(progress=False, refusal_factor=f, remodel=False)).report
            for f in (10.0, 3.0)]                    # (remodelled, its refused trials are few)
    for rep in runs:
        assert rep.status in ("converged", "max_iterations") and not rep.violated
    assert [h["delta"] for h in runs[0].history] != [h["delta"] for h in runs[1].history]
    with pytest.raises(ValueError, match="refusal_factor"):
        SolveOptions(refusal_factor=1.0)


def test_a_warm_start_with_multipliers_of_other_rows_starts_them_afresh(short_problem):
    """A keyframe made hard since the solve changes the constraint rows: the previous
    multipliers cannot be resumed, and the solve starts its continuation afresh instead of
    failing on their sizes."""
    from sketchmotion.solve import SolveOptions, solve_torch
    q, p, rep, state = solve_torch(short_problem, options=SolveOptions(max_iterations=2, progress=False),
                                   multipliers={"lambda": np.ones(3), "nu": np.ones(2), "mu": 1e5})
    me, mi = rep.rows["equality_rows"], rep.rows["inequality_rows"]
    assert len(state["lambda"]) == me and len(state["nu"]) == mi and state["mu"] < 1e5
    # stopped at its cap but projected: the report says so, and how the objective was moving
    assert rep.status == "max_iterations" and not rep.violated
    assert "meets every constraint" in rep.message and "over the last 2 steps" in rep.message


def test_the_cyclic_gc_pauses_during_the_solve_and_comes_back(short_problem):
    """A full collection walks every object of the process (86 ms of a broad jump's solve):
    the solve turns the cyclic collector off and gives it back as it was, also when a callback
    raises."""
    import gc
    from sketchmotion.solve import solve_torch
    inside = []
    solve_torch(short_problem, options=SolveOptions(progress=False, callback=lambda i: inside.append(gc.isenabled()) or True))
    assert inside == [False] and gc.isenabled()

    def boom(info):
        raise RuntimeError("callback failed")
    with pytest.raises(RuntimeError, match="callback failed"):
        solve_torch(short_problem, options=SolveOptions(progress=False, callback=boom))
    assert gc.isenabled()
    gc.disable()
    try:                                          # a caller that had it off keeps it off
        solve_torch(short_problem, options=SolveOptions(progress=False, callback=lambda i: True))
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_the_crouch_is_the_objectives_not_the_starts(broad_jump):
    """From the sketch as it is (start='sketch', the prior's transition poses blended in) the
    broad jump converges to the crouch the crouched start finds: the crouched start saves steps,
    it does not pick the crouch. Measured: 24 steps to objective 31.60 against 24 steps to 31.63,
    deepest knee / hip 97 / 106 deg both. (With the mass displacement between consecutive frames,
    before, the sketch start crawled 103 steps to the same folded crouch; before the
    refused-trial storms were fixed it stopped 'converged' after 60 steps at 39.47 with the knee
    at 43 deg, which read as a basin of its own.) An unknown start is refused."""
    from sketchmotion.transitions import leg_flexion
    flat = sm.synthesize("broad-jump", start="sketch", progress=False,
                         options=SolveOptions(progress=False, max_iterations=200))
    assert flat.report.status == "converged" and flat.quality()["flight_com_acceleration_error"] <= 1e-3
    assert abs(flat.report.objective - broad_jump.report.objective) < 0.01 * broad_jump.report.objective
    b = broad_jump.problem.stages[0][2]                     # the takeoff frame
    flex = lambda sol: [a[:b + 1].max() for a in leg_flexion(sol.problem.character, sol.motion.q)]  # noqa: E731
    np.testing.assert_allclose(flex(flat), flex(broad_jump), atol=5.0)      # knee, hip (deg)
    with pytest.raises(ValueError, match="start must be 'crouch' or 'sketch'"):
        sm.synthesize("broad-jump", start="standing")


def test_a_lifted_foot_stays_lifted_through_a_one_footed_stage():
    """The hop (tests/test_problem.py) solved without the prior: converged and physical, and the
    left foot, which no contact holds in the one-footed stage, stays at least SWING_CLEARANCE
    above the floor on its margin frames (by the kinematics module); without the margin the
    solve rested its toes on the floor there for 12 frames (a contact with no force)."""
    from sketchmotion.problem import GroundClearance
    from sketchmotion.problem.build import SWING_CLEARANCE
    from test_problem import one_foot_hop
    sol = sm.synthesize(one_foot_hop(), use_prior=False, progress=False)
    assert sol.report.status == "converged" and sol.quality()["flight_com_acceleration_error"] <= 1e-3
    ch, qt = sol.problem.character, torch.tensor(sol.motion.q)
    for t in sol.problem.inequalities:
        if isinstance(t, GroundClearance) and t.margin:
            on = np.flatnonzero(t.margin)
            y = body_points(ch, qt[on], t.body, t.points)[..., 1].numpy()
            assert y.min() >= SWING_CLEARANCE - 1e-6


def test_the_centre_of_pressure_weight_keeps_the_push_over_the_feet(broad_jump):
    """weights['pressure'] (off by default) penalizes the centre of pressure that the ground
    curves imply outside the supporting soles. At 10 the broad jump meets every tolerance and
    its push stays over the feet on more ground frames by the kinematics' own measure
    (kinematics/pressure.py: the share of frames more than 5 cm outside). It crawls to its
    minimum at the largest penalty (110 steps; at the default cap of 60 it stops 15% above),
    and keeps the default's folded crouch (measured: knee / hip 99 / 135 deg against 96 / 138;
    the 70 / 75 that this test once measured was a solve stopped early)."""
    from sketchmotion.solve.report import ground_pressure
    sol = sm.synthesize("broad-jump", weights={"pressure": 10.0}, progress=False,
                        options=SolveOptions(progress=False, max_iterations=150))
    assert sol.report.status == "converged" and not sol.report.violated
    assert sol.quality()["flight_com_acceleration_error"] <= 1e-3 and "pressure:0" in sol.report.objective_terms

    def share_out(s):
        d = ground_pressure(s.problem, s.motion.q)
        return np.mean(d[np.isfinite(d)] > 0.05)
    assert share_out(sol) < 0.5 * share_out(broad_jump)
    assert sol.quality()["pressure_outside_support"] == np.nanmax(ground_pressure(sol.problem, sol.motion.q))
