"""The CasADi/IPOPT backend solves the same Problem and reports in the torch solver's shape."""
import numpy as np
import pytest
import torch

from sketchmotion import load_sketch
from sketchmotion.examples import example_path
from sketchmotion.motion import Keyframe, Sketch
from sketchmotion.problem import build_problem, evaluate
from sketchmotion.solve.casadi_solver import IpoptOptions, kkt_residual, solve_casadi


# The DOF velocity weight of the small problems here: at the default 0.5 torch's tight
# continuation stops at a KKT residual of about 3e-3 of the objective gradient on them (5e-5 at
# 0.1, the weight these comparisons were measured with), so the two solvers are compared on
# the problems they both solve to their tolerances. The short jump is compared without the
# flight's spin rows (FlightSpin): with them IPOPT's minimum and torch's from there are 6e-6
# apart in objective and 0.02 mm in COM but one joint 0.14 rad apart, and IPOPT started at
# torch's cold solution moves its COM by 11.5 mm (both converged): a flat direction these
# comparisons do not pin, left open.
SMALL_PROBLEMS_DOF_VELOCITY = 0.1


@pytest.fixture(scope="module")
def short():
    sk = load_sketch(example_path("broad-jump"))
    # free ends (no rest poses): pinned to standing at frames 0 and 11 around a squat at frame 5
    # the problem has two minima 20% apart, which the two solvers reach one each
    return build_problem(Sketch(sk.character, 12, sk.fps, (Keyframe(5, {"pelvis:ty": 0.85}),), parts=sk.parts),
                         weights={"rest": 0.0, "dof_velocity": SMALL_PROBLEMS_DOF_VELOCITY})


def test_ipopt_runs_on_the_same_problem_and_reports_like_torch(short):
    q, params, rep, _ = solve_casadi(short, options=IpoptOptions(max_iterations=40))
    assert rep.backend == "casadi" and rep.status in ("converged", "max_iterations", "infeasible")
    assert q.shape == short.q_sketch.shape and params.shape == (short.n_params,)
    assert set(rep.violations) >= {"contact", "ground_linear", "ground_angular", "quaternion_norm", "clearance"}
    assert rep.iterations <= 40 and rep.rows["equality_rows"] > 0
    # IPOPT keeps the joint limits as bounds on x
    assert np.all(q >= short.lower - 1e-9) and np.all(q <= short.upper + 1e-9)
    # and it moves toward feasibility from the sketch, whose pelvis dips 7 cm with the feet planted
    # (so its soles sink through the floor): contacts and clearance within 1 mm after 40 steps
    start = evaluate(short, torch.tensor(short.q_sketch), torch.tensor(short.initial_params)).max_violation()
    assert start["contact"] > 0.05 and start["clearance"] > 0.05
    assert rep.violations["contact"] < 1e-3 and rep.violations["clearance"] < 1e-3


def test_one_solve_interface_for_both_backends(short):
    """solve(problem, backend) gives the same fields from both; options and multipliers are
    checked against the backend before anything runs."""
    from sketchmotion.solve import SolveOptions, SolveResult, solve
    a = solve(short, "torch", options=SolveOptions(max_iterations=3, progress=False))
    b = solve(short, "casadi", options=IpoptOptions(max_iterations=3))
    for r, backend in ((a, "torch"), (b, "casadi")):
        assert isinstance(r, SolveResult) and r.report.backend == backend
        assert r.q.shape == short.q_sketch.shape and r.params.shape == (short.n_params,)
        # the report's objective is the problem's at the returned point, whichever solver
        ev = evaluate(short, torch.tensor(r.q), torch.tensor(r.params))
        assert r.report.objective == pytest.approx(float(ev.objective), rel=1e-9)
    assert set(a.state) >= {"lambda", "nu", "mu"} and b.state is None
    with pytest.raises(TypeError, match="IpoptOptions"):
        solve(short, "casadi", options=SolveOptions())
    with pytest.raises(ValueError, match="multipliers"):
        solve(short, "casadi", multipliers=a.state)
    with pytest.raises(ValueError, match="'torch', 'casadi'"):
        solve(short, "snopt")


def test_bad_hessian_option_is_refused(short):
    with pytest.raises(ValueError, match="hessian"):
        solve_casadi(short, options=IpoptOptions(hessian="bfgs"))


def test_torch_and_ipopt_exact_hessian_reach_the_same_minimum(short):
    """The small problem (12 frames of the adult standing with a raised pelvis key): the torch
    solver and IPOPT with the exact Hessian both converge, to objectives within 1% and COM paths
    within 3 cm, and IPOPT started from the torch solution ends at the minimum it finds from the
    crouched start. Measured: objectives 0.62% apart (torch stops at a relative stationarity of
    1e-5, IPOPT goes on to its 1e-8), COM 2.4 cm, largest coordinate 0.25 rad: the
    valley is flat, so points that close in objective still differ visibly."""
    from sketchmotion.kinematics import center_of_mass
    from sketchmotion.problem.initial import crouch_start
    from sketchmotion.solve import SolveOptions, solve_torch
    pb = short
    # the tight continuation (SolveOptions.tight: mu from 10 to 1e3, 5 steps per penalty): the
    # default one ends 0.66% above IPOPT's minimum here (benchmarks/torch_vs_casadi.py), and
    # this check is about reaching the same minimum
    qt, pt, rt, _ = solve_torch(pb, crouch_start(pb), options=SolveOptions.tight(progress=False))
    qc, pc, rc, _ = solve_casadi(pb, crouch_start(pb), options=IpoptOptions(hessian="exact", max_iterations=200))
    assert rt.status == "converged" and rc.status == "converged", (rt.message, rc.message)
    # both are KKT points by CasADi's exact derivatives (least-squares multipliers): IPOPT's to
    # 1.0e-6 of the objective gradient, torch's to 1.4e-5 (measured); the sketch is not (0.29)
    k_ipopt, k_torch = kkt_residual(pb, qc, pc), kkt_residual(pb, qt, pt)
    assert k_ipopt["relative"] < 1e-5 and k_torch["relative"] < 3e-4, (k_ipopt, k_torch)
    assert kkt_residual(pb, *pb.start_point())["relative"] > 0.1
    assert not rt.violated and not rc.violated
    assert abs(rt.objective - rc.objective) <= 0.01 * rc.objective, (rt.objective, rc.objective)
    qw, _, rw, _ = solve_casadi(pb, qt, pt, options=IpoptOptions(hessian="exact", max_iterations=200))
    assert rw.status == "converged" and abs(rw.objective - rc.objective) <= 1e-6 * rc.objective
    com = lambda q: center_of_mass(pb.character, torch.as_tensor(q)).numpy()  # noqa: E731
    d_com = float(np.abs(com(qt) - com(qc)).max())
    d_q = float(np.abs(qt - qc).max())
    print(f"objective torch {rt.objective:.6g} ipopt {rc.objective:.6g}; largest COM difference {d_com * 100:.2f} cm, "
          f"largest coordinate difference {d_q:.3f}")
    assert d_com < 0.03


def _mirrored(ch, q):
    """Motions q (T, n) of the human mirrored through the sagittal plane x = 0: left and right
    swapped, the lateral translation and the rotations about y and z negated."""
    names = list(ch.dof_names)
    out = np.empty_like(q)
    for i, name in enumerate(names):
        body, dof = name.split(":")
        twin = {"l_": "r_", "r_": "l_"}[body[:2]] + body[2:] if body[:2] in ("l_", "r_") else body
        out[:, names.index(f"{twin}:{dof}")] = (-1.0 if dof in ("tx", "qy", "qz", "ry", "rz") else 1.0) * q[:, i]
    return out


def _differences(pb, qa, qb):
    """Largest COM distance (m), joint rotation (rad, quaternion joints) and other coordinate
    difference (rad or m) between two motions of pb, and whether qb is nearer mirrored (the
    problems here are left-right symmetric, so a minimum's mirror image is one too)."""
    from sketchmotion.kinematics import center_of_mass
    from sketchmotion.kinematics.fk import tables
    from sketchmotion.rotations_numpy import quat_angle
    com = lambda q: center_of_mass(pb.character, torch.as_tensor(q)).numpy()  # noqa: E731
    cols = tables(pb.character).quat_cols.numpy()
    other = np.setdiff1d(np.arange(qa.shape[1]), cols.reshape(-1))

    def diff(q):
        return (float(np.abs(com(qa) - com(q)).max()), float(quat_angle(qa[:, cols], q[:, cols]).max()),
                float(np.abs(qa[:, other] - q[:, other]).max()))
    plain, mirror = diff(qb), diff(_mirrored(pb.character, qb))
    return (*mirror, True) if mirror[1] < plain[1] else (*plain, False)


@pytest.fixture(scope="module")
def short_jump():
    """24 frames of the adult: a hop 15 cm up and 40 cm forward, keyed like the broad jump
    (pelvis only, at takeoff, peak and landing): ground 0-6, flight 7-13, ground 14-23."""
    sk = load_sketch(example_path("broad-jump"))
    y = sk.keyframes[0].values["pelvis:ty"]
    keys = tuple(Keyframe(f, {"pelvis:tx": 0.0, "pelvis:ty": y + dy, "pelvis:tz": z})
                 for f, dy, z in ((6, 0.0, 0.0), (10, 0.15, 0.2), (14, 0.0, 0.4)))
    return build_problem(Sketch(sk.character, 24, sk.fps, keys, "short jump", sk.parts),
                         weights={"dof_velocity": SMALL_PROBLEMS_DOF_VELOCITY}, rigid_spin=False)


@pytest.fixture(scope="module")
def short_jump_torch(short_jump):
    """The short jump solved by torch's tight continuation from the crouched start."""
    from sketchmotion.problem.initial import crouch_start
    from sketchmotion.solve import SolveOptions, solve_torch
    return solve_torch(short_jump, crouch_start(short_jump), options=SolveOptions.tight(progress=False))[:3]


def test_torch_and_ipopt_agree_on_the_short_jumps_minimum(short_jump, short_jump_torch):
    """A small jump: IPOPT with the exact Hessian from the crouched start finds a minimum, and
    torch's tight continuation started there stays at it (the same objective to 1e-5, the COM
    to a millimetre: the problem is left-right symmetric, so the comparison takes the nearer of
    the two mirror images). From the crouched start itself torch ends in a neighbouring
    minimum, the trunk piked in flight (the abdomen 1.4 rad from IPOPT's), at most 3% higher,
    where IPOPT warm-started stays in turn (the next test). Measured: IPOPT 117 iterations to
    0.895943, torch from there 386 steps to 0.895943 (3e-7 apart); torch cold 415 steps to
    0.911280. (With the mass displacement between consecutive frames, before, both found one
    minimum from the crouch, 1.836896, 1e-7 apart.)"""
    from sketchmotion.problem.initial import crouch_start
    from sketchmotion.solve import SolveOptions, solve_torch
    pb = short_jump
    assert [k for k, _, _ in pb.stages] == ["ground", "flight", "ground"]
    qc, pc, rc, _ = solve_casadi(pb, crouch_start(pb), options=IpoptOptions(hessian="exact", max_iterations=400))
    assert rc.status == "converged" and not rc.violated, rc.message
    qw, pw, rw = solve_torch(pb, qc, pc, options=SolveOptions.tight(progress=False))[:3]
    assert rw.status == "converged" and not rw.violated, rw.message
    assert abs(rw.objective - rc.objective) <= 1e-5 * rc.objective, (rw.objective, rc.objective)
    d_com, d_rot, d_other, mirrored = _differences(pb, qw, qc)
    print(f"short jump: objective ipopt {rc.objective:.7g}, torch from there {rw.objective:.7g}; COM "
          f"{d_com * 1000:.3f} mm, joint rotation {d_rot:.5f} rad, other coordinates {d_other:.5f}, mirrored {mirrored}")
    assert d_com < 0.001 and d_rot < 0.01 and d_other < 0.01
    qt, pt, rt = short_jump_torch
    assert rt.status == "converged" and not rt.violated
    assert rc.objective * (1 - 1e-4) <= rt.objective <= 1.03 * rc.objective, (rt.objective, rc.objective)


def test_ipopt_stays_at_the_torch_solution(short_jump, short_jump_torch):
    """Torch's tight continuation ends near a KKT point, and IPOPT with the exact Hessian
    started there (warm) converges at once without leaving it. The same check on the full broad
    jump (3117 unknowns) is a row of benchmarks/torch_vs_casadi.py: with the ball joints'
    limits the tight continuation needs 561 steps (207 s) there, to objective 14.07914, KKT
    residual 1.3e-4 of the objective gradient; IPOPT then converges in 39 iterations to
    14.07523 (2.8e-4 lower)."""
    pb = short_jump
    qt, pt, rt = short_jump_torch
    assert rt.status == "converged" and not rt.violated, rt.message
    assert kkt_residual(pb, qt, pt)["relative"] < 1e-3
    qc, pc, rc, _ = solve_casadi(pb, qt, pt, options=IpoptOptions(hessian="exact", max_iterations=150, warm=True))
    assert rc.status == "converged" and not rc.violated and rc.iterations <= 30, (rc.message, rc.iterations)
    assert abs(rc.objective - rt.objective) <= 1e-4 * rt.objective, (rt.objective, rc.objective)
    d_com, _, _, _ = _differences(pb, qt, qc)
    assert d_com < 0.001


def test_kkt_residual_refuses_a_point_of_another_shape(short):
    with pytest.raises(ValueError, match="a start needs q"):
        kkt_residual(short, np.zeros((3, 3)), np.zeros(short.n_params))
