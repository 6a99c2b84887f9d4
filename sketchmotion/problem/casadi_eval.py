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
from .terms import (COS_FLOOR, GRAVITY, SERIES_BELOW, BallLimit, CenterOfPressure, ContactPoint, CurveEnd, CurveShape,
                    FlightAngularMomentum, FlightCOM, FlightMomentum, FlightSpin,
                    GroundClearance,
                    GroundMomentum, Keyframe, Problem, QuaternionNorm, SegmentRotation, curve_basis, pressure_rows, rows_at,
                    theta_over_sin_series)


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


def casadi_problem_function(pb: Problem) -> ca.Function:
    """Function (q (n x T, column per frame), params) -> (equalities, inequalities, objective),
    with the terms in the problem's order (each term's residual flattened frame by frame)."""
    ch, T, n = pb.character, pb.n_frames, pb.character.n_dofs
    Q = ca.MX.sym("q", n, T)
    P = ca.MX.sym("params", max(pb.n_params, 1))
    F, G, com = _frame_functions(ch)
    R9, p3, c3 = F.map(T)(Q)                              # (9B, T), (3B, T), (3B, T)
    C = com.map(T)(c3)                                    # (3, T)
    dC, Lq = G.map(T - 1)(R9[:, :-1], R9[:, 1:], c3[:, :-1], c3[:, 1:])      # (3, T - 1) each
    M = float(tables(ch).total_mass)
    Lin, Ang = M * pb.fps * dC, pb.fps * Lq               # interval momenta
    g = _dm(GRAVITY)

    def par(name):
        off, size = pb.params[name]
        return P[off:off + size]

    eqs, ineqs = [], []
    for t in pb.equalities:
        at = rows_at(t)
        f = None if at is None else list(at)
        if isinstance(t, Keyframe):
            r = ca.vertcat(*[Q[d, fr] - v for fr, d, v in zip(t.frames, t.dofs, t.values)])
        elif isinstance(t, ContactPoint):
            r = ca.vec(_body_point(R9, p3, t.body, t.local)[:, f] - _dm(t.world))
        elif isinstance(t, FlightCOM):
            pp = par(t.param)
            tau = _dm(((np.asarray(f) - f[0]) / pb.fps)[None])
            r = ca.vec(C[:, f] - (pp[0:3] @ ca.DM.ones(1, len(f)) + pp[3:6] @ tau + 0.5 * g @ tau ** 2))
        elif isinstance(t, FlightMomentum):
            tau = _dm(((np.asarray(f) + 0.5 - t.first) / pb.fps)[None])
            r = ca.vec(Lin[:, f] - M * (par(t.param)[3:6] @ ca.DM.ones(1, len(f)) + g @ tau))
        elif isinstance(t, FlightAngularMomentum):
            r = ca.vec(Ang[:, f] - par(t.param) @ ca.DM.ones(1, len(f)))
        elif isinstance(t, GroundMomentum):
            knots = ca.reshape(par(t.param), 3, 4)                      # columns p1..p4
            mid = (np.asarray(f) + 0.5) / pb.fps
            H, h_in, h_out = curve_basis(mid, mid[0], mid[-1], t.knots)
            val = Lin if t.quantity == "linear" else Ang
            S = knots @ _dm(H) + _dm(np.asarray(t.slope_in)[:, None] * h_in[None]) \
                + _dm(np.asarray(t.slope_out)[:, None] * h_out[None])
            r = ca.vec(val[:, f] - S)
        elif isinstance(t, CurveEnd):
            r = par(t.param)[t.entries] - _dm(t.value)
        elif isinstance(t, FlightSpin):
            spin = _spin_function(ch, pb.fps)
            r = ca.vec(spin.map(len(f))(R9[:, [k - 1 for k in f]], R9[:, f], R9[:, [k + 1 for k in f]]))
        elif isinstance(t, QuaternionNorm):
            cols = tables(ch).quat_cols.numpy()
            sq = Q[cols.reshape(-1).tolist(), :] ** 2                    # (4J, T)
            r = ca.vec(_dm(np.kron(np.eye(len(cols)), np.ones((1, 4)))) @ sq - 1)
        else:
            raise NotImplementedError(f"the CasADi backend does not support the equality term {type(t).__name__}")
        eqs.append(r)
    for t in pb.inequalities:
        if isinstance(t, GroundClearance):
            ys = ca.vertcat(*[_body_point(R9, p3, t.body, x)[1, :] for x in t.points])   # (K, T)
            low = t.lowest()
            ineqs.append(ca.vec(ys - (float(low) if low.ndim == 0 else ca.repmat(ca.DM(low[:, 0]).T, len(t.points), 1))))
        elif isinstance(t, BallLimit):
            a, b = t.coefficients()
            w = Q[list(t.cols), :]                                         # (J, T)
            ineqs.append(ca.vec(_dm(np.repeat(a[:, None], T, 1)) * w ** 2 - _dm(np.repeat(b[:, None], T, 1))))
        elif isinstance(t, CurveShape):
            ineqs.append(_curve_shape(par(t.param)))
        elif isinstance(t, CenterOfPressure):
            ineqs.append(_pressure(t, pb, par, C, M))
        elif isinstance(t, SegmentRotation):
            ineqs.append(_segment_rotation(t, R9))
        else:
            raise NotImplementedError(f"the CasADi backend does not support the inequality term {type(t).__name__}")
    obj = 0
    qs = _dm(pb.q_sketch.T)
    md = casadi_functions(ch)["mass_displacement"]
    for o in pb.objectives:
        if isinstance(o, Keyframe):                                   # a soft keyframe
            v = ca.sumsqr(ca.vertcat(*[Q[d, fr] - val for fr, d, val in zip(o.frames, o.dofs, o.values)]))
        elif isinstance(o, CurveShape):
            v = ca.sumsqr(ca.fmin(_curve_shape(par(o.param)) / _dm(o.units()), 0))
        elif isinstance(o, CenterOfPressure):
            v = ca.sumsqr(ca.fmin(_pressure(o, pb, par, C, M), 0))
        elif isinstance(o, SegmentRotation):
            v = ca.sumsqr(ca.fmin(_segment_rotation(o, R9), 0))
        elif o.kind == "mass_displacement":
            v = ca.sum2(md.map(T)(Q, qs))
        elif o.kind == "dof_velocity":
            d = list(o.dofs)
            v = ca.sumsqr(Q[d, 1:] - Q[d, :-1])
        elif o.kind == "sketch":
            d = list(o.dofs)
            v = ca.sumsqr(Q[d, :] - qs[d, :])
        elif o.kind == "static_balance":
            fr = list(o.frames)
            v = ca.sumsqr(C[0, fr] - o.target[0]) + ca.sumsqr(C[2, fr] - o.target[2])
        else:
            raise NotImplementedError(f"the CasADi backend does not support the objective {o.kind!r}")
        obj = obj + o.weight * v
    return ca.Function("problem", [Q, P], [ca.vertcat(*eqs) if eqs else ca.MX(0, 1),
                                          ca.vertcat(*ineqs) if ineqs else ca.MX(0, 1), obj],
                       ["q", "params"], ["equalities", "inequalities", "objective"])


def _segment_rotation(t: SegmentRotation, R9: ca.MX):
    """The term's rows, interval after interval (its bodies' rows each), as the torch evaluator's."""
    a, b = t.coefficients()
    f = list(t.intervals)
    tr = ca.vertcat(*[ca.sum1(R9[9 * k:9 * k + 9, f] * R9[9 * k:9 * k + 9, [i + 1 for i in f]])
                      for k in t.bodies])                                # (J, F)
    return ca.vec(_dm(np.repeat(a[:, None], len(f), 1)) * tr - _dm(np.repeat(b[:, None], len(f), 1)))


def _theta_over_sin(c):
    """theta / sin(theta) from cos(theta), as the torch evaluator's (series near 0)."""
    u = 1 - c
    cs = ca.fmax(ca.fmin(c, 1 - SERIES_BELOW), COS_FLOOR)
    return ca.if_else(u < SERIES_BELOW, theta_over_sin_series(ca.fmax(ca.fmin(u, SERIES_BELOW), 0)),
                      ca.acos(cs) / ca.sqrt(1 - cs * cs))


def _spin_function(ch, fps: float) -> ca.Function:
    """Per flight frame, from the rotations (9B each, column-major per body) of the frame before,
    the frame and the frame after: the three rows of :class:`FlightSpin`."""
    from .torch_eval import spin_tables
    cov, inertia = spin_tables(ch)
    B = ch.n_bodies
    R09, R19, R29 = (ca.SX.sym(n, 9 * B) for n in ("R0", "R1", "R2"))
    vee = lambda A: ca.vertcat(A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1])  # noqa: E731
    out = ca.SX.zeros(3)
    for b in range(B):
        R0, R1, R2 = (ca.reshape(x[9 * b:9 * b + 9], 3, 3) for x in (R09, R19, R29))
        Mr = R2 @ R0.T
        lam = _theta_over_sin(0.5 * (Mr[0, 0] + Mr[1, 1] + Mr[2, 2] - 1)) * 0.5 * vee(Mr)
        S = _dm(cov[b])
        out += R1 @ _dm(inertia[b]) @ R1.T @ lam - vee(R1 @ S @ R0.T) - vee(R2 @ S @ R1.T)
    return ca.Function("spin", [R09, R19, R29], [out * (0.5 * fps)])


def _pressure(t: CenterOfPressure, pb: Problem, par, C, M: float):
    """The term's rows, interval after interval (its five rows each), as the torch evaluator's."""
    f = list(t.intervals)
    Hd, ramp = t.tables(pb.fps)
    dlin = ca.reshape(par(t.linear), 3, 4) @ _dm(Hd) + _dm(ramp.T)          # (3, F): columns p1..p4
    tau = ca.reshape(par(t.angular), 3, 4) @ _dm(Hd)
    c = 0.5 * (C[:, f] + C[:, [k + 1 for k in f]])
    box = _dm(np.asarray(t.bounds).T)                                       # (4, F)
    rows = pressure_rows([c[k, :] for k in range(3)], [dlin[k, :] for k in range(3)], [tau[k, :] for k in range(3)],
                         [box[k, :] for k in range(4)], t.floor, -GRAVITY[1] * M)
    return ca.vec(ca.vertcat(*rows))


def _curve_shape(k):
    p1, p2, p3, p4 = k[0:3], k[3:6], k[6:9], k[9:12]
    return ca.vertcat(p1 - p2, (p1 - p2) - (p3 - p4), -(p2 - p4) * (p3 - p4))


def _body_point(R9: ca.MX, p3: ca.MX, body: int, x) -> ca.MX:
    """World positions (3, T) of the body-frame point x: R x + p with R stored column-major."""
    R = R9[9 * body:9 * body + 9, :]
    return x[0] * R[0:3, :] + x[1] * R[3:6, :] + x[2] * R[6:9, :] + p3[3 * body:3 * body + 3, :]
