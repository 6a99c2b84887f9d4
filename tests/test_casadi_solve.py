"""The CasADi/IPOPT backend solves the same Problem and reports in the torch solver's shape."""
import numpy as np
import pytest
import torch

from sketchmotion import load_sketch
from sketchmotion.examples import example_path
from sketchmotion.motion import Keyframe, Sketch
from sketchmotion.problem import build_problem, evaluate
from sketchmotion.solve.casadi_solver import IpoptOptions, solve_casadi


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
