"""The CasADi/IPOPT backend solves the same Problem and reports in the torch solver's shape."""
import numpy as np
import pytest
import torch

from sketchmotion import load_sketch
from sketchmotion.examples import example_path
from sketchmotion.motion import Keyframe, Sketch
from sketchmotion.problem import build_problem, evaluate
from sketchmotion.solve.casadi_solver import IpoptOptions, kkt_residual, solve_casadi


@pytest.fixture(scope="module")
def short():
    sk = load_sketch(example_path("broad-jump"))
    return build_problem(Sketch(sk.character, 12, sk.fps, (Keyframe(5, {"pelvis:ty": 0.85}),), parts=sk.parts))


def test_ipopt_runs_on_the_same_problem_and_reports_like_torch(short):
    q, params, rep = solve_casadi(short, options=IpoptOptions(max_iterations=40))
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
    # the tight continuation (mu from 10 to 1e3, 5 steps per penalty, never ended early): the
    # default one ends 0.65% above IPOPT's minimum here (benchmarks/torch_vs_casadi.py), and
    # this check is about reaching the same minimum
    tight = SolveOptions(progress=False, max_iterations=80, rel_gain=1e-7, mu0=10.0, mu_max=1e3, inner_iterations=5,
                         inner_gain=0.0)
    qt, pt, rt, _ = solve_torch(pb, crouch_start(pb), options=tight)
    qc, pc, rc = solve_casadi(pb, crouch_start(pb), options=IpoptOptions(hessian="exact", max_iterations=200))
    assert rt.status == "converged" and rc.status == "converged", (rt.message, rc.message)
    # both are KKT points by CasADi's exact derivatives (least-squares multipliers): IPOPT's to
    # 3.6e-7 of the objective gradient, torch's to 1.4e-5 (measured); the sketch is not (0.29)
    k_ipopt, k_torch = kkt_residual(pb, qc, pc), kkt_residual(pb, qt, pt)
    assert k_ipopt["relative"] < 1e-5 and k_torch["relative"] < 3e-4, (k_ipopt, k_torch)
    assert kkt_residual(pb, *pb.start_point())["relative"] > 0.1
    assert not rt.violated and not rc.violated
    assert abs(rt.objective - rc.objective) <= 0.01 * rc.objective, (rt.objective, rc.objective)
    qw, _, rw = solve_casadi(pb, qt, pt, options=IpoptOptions(hessian="exact", max_iterations=200))
    assert rw.status == "converged" and abs(rw.objective - rc.objective) <= 1e-6 * rc.objective
    com = lambda q: center_of_mass(pb.character, torch.as_tensor(q)).numpy()  # noqa: E731
    d_com = float(np.abs(com(qt) - com(qc)).max())
    d_q = float(np.abs(qt - qc).max())
    print(f"objective torch {rt.objective:.6g} ipopt {rc.objective:.6g}; largest COM difference {d_com * 100:.2f} cm, "
          f"largest coordinate difference {d_q:.3f}")
    assert d_com < 0.03


def test_kkt_residual_refuses_a_point_of_another_shape(short):
    with pytest.raises(ValueError, match="a start needs q"):
        kkt_residual(short, np.zeros((3, 3)), np.zeros(short.n_params))
