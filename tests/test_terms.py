"""Every registered term kind, hard and soft, on a short random motion: its layout's row count
is the evaluator's, its torch rows equal its CasADi rows, and the solver's coloured Jacobian of
its rows equals the dense one. A new kind joins by registering (and giving ``example``)."""
import numpy as np
import pytest
import torch

from sketchmotion import preset
from sketchmotion.kinematics import tables
from sketchmotion.problem import KINDS, Problem, evaluate
from sketchmotion.problem.casadi_eval import casadi_problem_function
from sketchmotion.solve import Residuals

T = 8
CASES = [(k, role) for k in sorted(KINDS) for role in ("hard", "soft")
         if (role == "hard" and KINDS[k].sense != "objective")
         or (role == "soft" and "weight" in KINDS[k].__dataclass_fields__)]


def _problem(kind: str, role: str):
    """An 8-frame problem of the adult holding one term of ``kind`` (hard or soft), a random
    point near its sketch and random parameters."""
    rng = np.random.default_rng(sum(map(ord, kind)))
    ch = preset("adult-male")
    q0 = np.tile(ch.default_q(), (T, 1))
    q0[:, 1] += 0.9
    lo, hi = ch.dof_bounds()
    qc = tables(ch).quat_cols.numpy()
    lin = np.setdiff1d(np.arange(ch.n_dofs), qc.reshape(-1))

    def jiggle(q, s, unit=True):
        q = q.copy()
        q[:, lin] += rng.normal(scale=s, size=(T, len(lin)))
        for j in qc:                                       # small random turns
            q[:, j] += rng.normal(scale=s, size=(T, 4))
            if unit:
                q[:, j] /= np.linalg.norm(q[:, j], axis=1, keepdims=True)
        return q
    sketch = jiggle(q0, 0.05)
    pb = Problem(ch, 30.0, sketch, lo, hi)
    term = KINDS[kind].example(pb, rng)
    if role == "soft":
        pb.objectives.append(term)
    else:
        (pb.equalities if KINDS[kind].sense == "equality" else pb.inequalities).append(term)
    q = jiggle(sketch, 0.1, unit=False)          # (the kinematics normalize; the norm rows read them raw)
    params = rng.normal(scale=3.0, size=pb.n_params)
    return pb, term, q, params


@pytest.mark.parametrize("kind,role", CASES)
def test_layout_torch_casadi(kind, role):
    pb, term, q, params = _problem(kind, role)
    ev = evaluate(pb, torch.tensor(q), torch.tensor(params))
    rows = {**ev.equalities, **ev.inequalities, **ev.residuals}[term.name]
    assert rows.numel() == pb.sizes([term])[term.name] > 0
    assert float(rows.abs().max()) > 1e-6                       # not trivially zero at this point
    F = casadi_problem_function(pb)
    eq, ineq, obj = (np.asarray(x).reshape(-1) for x in F(q.T, params if len(params) else np.zeros(1)))
    if role == "hard":
        np.testing.assert_allclose(np.concatenate([eq, ineq]), rows.numpy(), rtol=1e-9, atol=1e-9 * float(rows.abs().max()))
    np.testing.assert_allclose(obj[0], float(ev.objective), rtol=1e-9)


@pytest.mark.parametrize("kind,role", CASES)
def test_coloured_jacobian_is_the_dense_one(kind, role):
    pb, term, q, params = _problem(kind, role)
    R = Residuals(pb)
    z = np.concatenate([q.reshape(-1), params])
    lin = R.jacobian(z)
    dense = torch.func.jacfwd(R)(torch.as_tensor(z)).numpy() @ R.space.P(z).toarray()
    np.testing.assert_allclose(lin.values.numpy(), R(torch.as_tensor(z)).numpy(), rtol=1e-12, atol=1e-12)
    J = lin.J.toarray()
    # (the quaternion norms' rows do not change along the rotation-vector steps: all zero)
    scale = max(np.abs(dense).max(), 1.0)
    np.testing.assert_allclose(J, dense, atol=1e-9 * scale, rtol=0)
    # the products the solver uses agree with the matrix
    rng = np.random.default_rng(1)
    v, d = rng.normal(size=R.m), rng.normal(size=R.space.Nt)
    np.testing.assert_allclose(lin.rmatvec(v), J.T @ v, atol=1e-9 * scale * R.m ** 0.5)
    np.testing.assert_allclose(lin.matvec(d), J @ d, atol=1e-9 * scale * R.space.Nt ** 0.5)
    w = rng.uniform(0.5, 2.0, R.m)
    H = lin.gauss_newton(w).toarray()
    np.testing.assert_allclose(H, J.T @ (w[:, None] * J), atol=1e-9 * scale ** 2 * R.m)


def test_every_kind_is_checked():
    """Each kind's module registers it; an unregistered term is refused by both evaluators."""
    from dataclasses import dataclass

    from sketchmotion.problem.terms import Term
    # every kind brings its own example (the base's refuses), so CASES covers each
    assert len(KINDS) >= 19 and all(k.example.__func__ is not Term.example.__func__ for k in KINDS.values())

    @dataclass(frozen=True)
    class Elsewhere(Term):
        name: str
    pb, _, q, params = _problem("Keyframe", "hard")
    pb.equalities.append(Elsewhere("elsewhere"))
    with pytest.raises(NotImplementedError, match="Elsewhere"):
        evaluate(pb, torch.tensor(q), torch.tensor(params))
    with pytest.raises(NotImplementedError, match="Elsewhere"):
        casadi_problem_function(pb)
