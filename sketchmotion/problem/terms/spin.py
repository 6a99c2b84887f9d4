"""A flight's spin read rigidly about each frame: two discretisations of one constant angular
momentum (:class:`FlightSpin`)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ...kinematics.dual import constant
from ...kinematics.fk import tables
from ...kinematics.rotations_torch import matmul_cm
from .base import Term, constants, f64, long, register, repeat

SERIES_BELOW = 1e-2          # u = 1 - cos(theta) under which theta / sin(theta) is its series
COS_FLOOR = -0.99            # cos(theta) floor (172 degrees): theta / sin(theta) grows without bound at 180


def theta_over_sin_series(u, k=float):
    """theta / sin(theta) for small ``u = 1 - cos(theta)`` (below 1e-2: error under 1e-12),
    plain arithmetic for torch tensors and CasADi expressions alike; ``k`` makes each number a
    constant of u's kind (the torch evaluator's forward-mode duals)."""
    return k(1.0) + u * (k(1 / 3) + u * (k(2 / 15) + u * (k(2 / 35) + u * k(8 / 315))))


def theta_over_sin(c: torch.Tensor) -> torch.Tensor:
    """theta / sin(theta) from c = cos(theta): its series near 0, the closed form elsewhere (each
    branch fed inputs where it is finite, so neither mode of differentiation meets a NaN)."""
    k = lambda v: constant(v, c)  # noqa: E731
    one = k(1.0)
    u = one - c
    near = u < k(SERIES_BELOW)
    un = torch.where(near, u, k(0.0))
    series = theta_over_sin_series(un, k)
    cs = torch.where(near, k(0.0), torch.maximum(c, k(COS_FLOOR)))
    return torch.where(near, series, torch.acos(cs) / torch.sqrt(one - cs * cs))


def _vee(A: torch.Tensor) -> torch.Tensor:
    """(3, ...) vee(A - A^T) of matrices A (3, 3, ...)."""
    return torch.stack([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])


def spin_tables(ch) -> tuple[np.ndarray, np.ndarray]:
    """Each body's mass covariance about its COM and its inertia there (B, 3, 3), body frame,
    body order."""
    tb = tables(ch)
    m, c, S2 = tb.masses.numpy(), tb.coms.numpy(), tb.second_moments.numpy()
    cov = S2 - m[:, None, None] * np.einsum("bi,bj->bij", c, c)
    return cov, np.trace(cov, axis1=1, axis2=2)[:, None, None] * np.eye(3) - cov


def spin_parts(R0, R1, R2, cov, inertia, fps: float, like) -> torch.Tensor:
    """Each body's share (3, B, F) of :class:`FlightSpin`'s rows from its rotations at the frames
    before, at and after each row's frame (3, 3, B, F)."""
    T = lambda A: A.transpose(0, 1)  # noqa: E731
    half = constant(0.5, like)
    Mr = matmul_cm(R2, T(R0))                                            # R_t+1 R_t-1^T
    cth = half * (Mr[0, 0] + Mr[1, 1] + Mr[2, 2] - constant(1.0, like))
    lam = theta_over_sin(cth) * (half * _vee(Mr))                        # (3, B, F) rotation vectors
    S, inertia = constant(cov, like), constant(inertia, like)
    chord = _vee(matmul_cm(matmul_cm(R1, S), T(R0))) + _vee(matmul_cm(matmul_cm(R2, S), T(R1)))
    body = (R1 * lam[:, None]).sum(0)                                   # R_t^T lam
    spin = (R1 * (inertia * body[None]).sum(1)[None]).sum(1)            # R_t I R_t^T lam
    return (spin - chord) * constant(0.5 * float(fps), like)


@register
@dataclass(frozen=True)
class FlightSpin(Term):
    """At each flight frame t in ``frames`` (with both neighbours), the angular momentum read
    rigidly about the frame (each body's COM and orientation by central differences: the spin
    ``R_t I_b R_t^T log(R_{t+1} R_{t-1}^T) / 2h``) equals the average of the interval momenta on
    either side (the mass points moving straight), which the flight holds at its L. The COMs'
    parts agree by construction, so the rows (3 per frame) are the spins' difference,
    ``sum_b (R_t I_b R_t^T Lambda_b / 2 - (vee(A_{t-1}) + vee(A_t)) / 2) fps`` with
    ``A_s = R_{s+1} S_b R_s^T - R_s S_b R_{s+1}^T`` (S_b the mass covariance about the body's
    COM). Two discretisations then read the same constant L: one that straight-line mass points
    satisfy while limbs whip round between frames no longer does. ``scale`` as
    :class:`~.flight.FlightAngularMomentum`'s."""
    name: str
    frames: tuple[int, ...]
    scale: float = 1.0

    own_jacobian = True

    @classmethod
    def example(cls, problem, rng):
        return cls("flight_spin:ex", (1, 2, 4), scale=0.7)

    def layout(self, problem):
        return repeat(self.frames, 3), ()            # frame a: frames a - 1, a, a + 1

    def tables(self, problem):
        """The term's frames (F,) and its bodies' covariances and inertias as (3, 3, B, 1)
        tensors, level order."""
        def make():
            order = tables(problem.character).level_order.numpy()
            cov, inertia = spin_tables(problem.character)
            return (long(self.frames),) + tuple(f64(x[order]).permute(1, 2, 0)[..., None] for x in (cov, inertia))
        return constants(self, make)

    def torch(self, ctx):
        f, cov, inertia = self.tables(ctx.problem)
        rot = ctx.rotations()
        parts = spin_parts(rot(f - 1), rot(f), rot(f + 1), cov, inertia, ctx.fps, ctx.q)
        return parts.sum(1).T.reshape(-1)

    def casadi(self, ctx):
        import casadi as ca
        f = list(self.frames)
        fn = _spin_function(ctx.character, ctx.fps)
        return ca.vec(fn.map(len(f))(ctx.R9[:, [k - 1 for k in f]], ctx.R9[:, f], ctx.R9[:, [k + 1 for k in f]]))

    def coupled_jacobian(self, problem, lin, n_colours: int, window: int):
        """The rows (unscaled) and their compressed Jacobian columns (n_colours, rows): each
        body's share of the rows is differentiated along the three world axes at each of the
        row's three frames (all bodies at once, each share reading its own body only), then a
        step coordinate's derivative is the sum over the bodies it turns of its axis against
        those (nine products per term instead of one per colour). Colour r n_t + k moves step
        coordinate k on the frames t = r (mod ``window``)."""
        nt, R, W = lin.nt, lin.X[:, :3], lin.W
        f, cov, inertia = self.tables(problem)
        Rs = tuple(R[..., f + k] for k in (-1, 0, 1))                       # (3, 3, B, F)
        parts = lambda *r: spin_parts(*r, cov, inertia, problem.fps, r[0])  # noqa: E731
        values = parts(*Rs).sum(1).T.reshape(-1)
        skew = torch.zeros(3, 3, 3, dtype=R.dtype)                            # [e_a]x
        for a, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):
            skew[a, j, i], skew[a, i, j] = 1.0, -1.0
        # the nine directions (frame s, axis a): [e_a]x R_s at frame s, nothing at the others
        turned = [matmul_cm(skew[a][:, :, None, None], Rs[s]) for s in range(3) for a in range(3)]
        zero = torch.zeros_like(Rs[0])
        tangents = tuple(torch.stack([turned[3 * s + a] if k == s else zero for s in range(3) for a in range(3)])
                         for k in range(3))
        G = torch.func.vmap(lambda *d: torch.func.jvp(parts, Rs, d)[1])(*tangents)
        G = G.reshape(3, 3, *G.shape[1:])                                  # (frame, axis, row, B, F)
        F = len(f)
        JV = torch.zeros(n_colours, F * 3, dtype=R.dtype)
        rows = (torch.arange(F)[:, None] * 3 + torch.arange(3)).reshape(1, F, 3)
        for s in range(3):
            fr = f + s - 1
            d = torch.einsum("kb,arbf,kaf->kfr", lin.turns, G[s], W[:, :, fr])   # (n_t, F, 3)
            colour = ((fr % window) * nt)[None, :, None] + torch.arange(nt)[:, None, None]
            JV.index_put_((colour.expand(nt, F, 3), rows.expand(nt, F, 3)), d, accumulate=True)
        return values, JV


def _casadi_theta_over_sin(c):
    """theta / sin(theta) from cos(theta), as :func:`theta_over_sin` (series near 0)."""
    import casadi as ca
    u = 1 - c
    cs = ca.fmax(ca.fmin(c, 1 - SERIES_BELOW), COS_FLOOR)
    return ca.if_else(u < SERIES_BELOW, theta_over_sin_series(ca.fmax(ca.fmin(u, SERIES_BELOW), 0)),
                      ca.acos(cs) / ca.sqrt(1 - cs * cs))


def _spin_function(ch, fps: float):
    """Per flight frame, from the rotations (9B each, column-major per body) of the frame before,
    the frame and the frame after: the three rows of :class:`FlightSpin`."""
    import casadi as ca
    cov, inertia = spin_tables(ch)
    B = ch.n_bodies
    R09, R19, R29 = (ca.SX.sym(n, 9 * B) for n in ("R0", "R1", "R2"))
    vee = lambda A: ca.vertcat(A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1])  # noqa: E731
    out = ca.SX.zeros(3)
    for b in range(B):
        R0, R1, R2 = (ca.reshape(x[9 * b:9 * b + 9], 3, 3) for x in (R09, R19, R29))
        Mr = R2 @ R0.T
        lam = _casadi_theta_over_sin(0.5 * (Mr[0, 0] + Mr[1, 1] + Mr[2, 2] - 1)) * 0.5 * vee(Mr)
        S = ca.DM(cov[b])
        out += R1 @ ca.DM(inertia[b]) @ R1.T @ lam - vee(R1 @ S @ R0.T) - vee(R2 @ S @ R1.T)
    return ca.Function("spin", [R09, R19, R29], [out * (0.5 * fps)])
