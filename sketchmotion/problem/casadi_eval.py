"""Evaluate a :class:`~sketchmotion.problem.terms.Problem` with CasADi: the same terms as
:mod:`.torch_eval`, as one symbolic ``casadi.Function`` of (q, params) -> (equalities,
inequalities, objective), built from the per-frame kinematics of
:mod:`sketchmotion.kinematics.casadi_twin` mapped over frames.

Momentum follows the torch path exactly: per interval between neighbouring frames, that of the
mass moving straight from its place at one frame to its place at the next
(:func:`sketchmotion.kinematics.interval_momentum`), here from the bodies' world rotations and
COMs (per body, its COM's part plus ``vee(R_{t+1} Sigma R_t^T - R_t Sigma R_{t+1}^T)`` with
``Sigma`` the mass covariance about the body's COM).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..kinematics.casadi_twin import _dm, _world, casadi_functions
from ..kinematics.fk import tables
from .terms import Problem, kind_of


def _frame_functions(ch):
    """Per frame: world rotations (9B, column-major per body), positions (3B) and body COMs (3B);
    per interval between two frames, from both frames' rotations and body COMs: the COM's
    displacement and ``Q - M C_t x C_{t+1}`` (:func:`sketchmotion.kinematics.interval_momentum`
    times 1 / fps)."""
    tb = tables(ch)
    q = ca.SX.sym("q", ch.n_dofs)
    Rw, pw = _world(ch, q)
    c = tb.coms.numpy()
    cb = [pw[b] + Rw[b] @ _dm(c[b]) for b in range(ch.n_bodies)]
    F = ca.Function("frame", [q], [ca.vertcat(*[ca.reshape(R, 9, 1) for R in Rw]), ca.vertcat(*pw),
                                   ca.vertcat(*cb)])
    B = ch.n_bodies
    Ra, Rb, ca_, cb_ = (ca.SX.sym(n, k * B) for n, k in (("Ra", 9), ("Rb", 9), ("ca", 3), ("cb", 3)))
    m, S = tb.masses.numpy(), tb.second_moments.numpy()
    cov = S - m[:, None, None] * np.einsum("bi,bj->bij", c, c)       # mass covariance about each COM
    M = float(m.sum())
    Ca = sum((m[b] * ca_[3 * b:3 * b + 3] for b in range(B)), ca.SX.zeros(3)) / M
    Cb = sum((m[b] * cb_[3 * b:3 * b + 3] for b in range(B)), ca.SX.zeros(3)) / M
    Q = ca.SX.zeros(3)
    for b in range(B):
        # the integral of x_t x x_{t+1} over the body: its COM's part plus, for the points about
        # the COM (covariance Sigma), vee(R_{t+1} Sigma R_t^T - R_t Sigma R_{t+1}^T)
        A = ca.reshape(Rb[9 * b:9 * b + 9], 3, 3) @ _dm(cov[b]) @ ca.reshape(Ra[9 * b:9 * b + 9], 3, 3).T
        Q += ca.vertcat(A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]) \
            + m[b] * ca.cross(ca_[3 * b:3 * b + 3], cb_[3 * b:3 * b + 3])
    G = ca.Function("interval", [Ra, Rb, ca_, cb_], [Cb - Ca, Q - M * ca.cross(Ca, Cb)])
    com = ca.Function("com", [ca_], [Ca])
    return F, G, com


class CasadiContext:
    """What the term kinds' CasADi rows read: the poses ``Q`` (n x T, a column per frame), the
    parameters ``P`` (:meth:`param`), the sketch ``qs`` (n x T), the bodies' world rotations
    ``R9`` (9B x T, column-major per body) and positions ``p3`` (3B x T), the COM ``C`` (3 x T),
    the interval momenta ``Lin`` and ``Ang`` (3 x T - 1), the total mass ``M`` and the
    character's per-frame CasADi functions ``kinematics``."""

    def __init__(self, pb: Problem):
        ch = self.character = pb.character
        self.problem, self.fps, self.T = pb, pb.fps, pb.n_frames
        self.Q = ca.MX.sym("q", ch.n_dofs, self.T)
        self.P = ca.MX.sym("params", max(pb.n_params, 1))
        F, G, com = _frame_functions(ch)
        self.R9, self.p3, c3 = F.map(self.T)(self.Q)                   # (9B, T), (3B, T), (3B, T)
        self.C = com.map(self.T)(c3)                                    # (3, T)
        dC, Lq = G.map(self.T - 1)(self.R9[:, :-1], self.R9[:, 1:], c3[:, :-1], c3[:, 1:])
        self.M = float(tables(ch).total_mass)
        self.Lin, self.Ang = self.M * pb.fps * dC, pb.fps * Lq          # interval momenta
        self.qs = _dm(pb.q_sketch.T)
        self.kinematics = casadi_functions(ch)

    def param(self, name: str):
        off, size = self.problem.params[name]
        return self.P[off:off + size]

    def body_point(self, body: int, x):
        """World positions (3, T) of the body-frame point x: R x + p with R stored column-major."""
        R = self.R9[9 * body:9 * body + 9, :]
        return x[0] * R[0:3, :] + x[1] * R[3:6, :] + x[2] * R[6:9, :] + self.p3[3 * body:3 * body + 3, :]


def casadi_problem_function(pb: Problem) -> ca.Function:
    """Function (q (n x T, column per frame), params) -> (equalities, inequalities, objective),
    with the terms in the problem's order (each term's residual flattened frame by frame)."""
    pb.check()
    ctx = CasadiContext(pb)
    eqs = [t.casadi(ctx) for t in pb.equalities]
    ineqs = [t.casadi(ctx) for t in pb.inequalities]
    obj = 0
    for o in pb.objectives:
        sense = kind_of(o).sense
        if sense == "objective":
            v = o.casadi_value(ctx)
        else:                                        # a constraint kind, soft: over its units
            r = o.casadi(ctx) / _dm(np.broadcast_to(np.asarray(o.units(), dtype=np.float64), (pb.sizes([o])[o.name],)))
            v = ca.sumsqr(r if sense == "equality" else ca.fmin(r, 0))
        obj = obj + o.weight * v
    return ca.Function("problem", [ctx.Q, ctx.P], [ca.vertcat(*eqs) if eqs else ca.MX(0, 1),
                                                  ca.vertcat(*ineqs) if ineqs else ca.MX(0, 1), obj],
                       ["q", "params"], ["equalities", "inequalities", "objective"])
