"""The problem as one vector function of z = [q.flatten(), params] with a sparse Jacobian in the
solver's step space.

Every term's residual at a row "anchored" at frame a depends only on the poses of frames a - 1
to a + 1 (the momentum of the interval a..a+1 is anchored at a; a flight's rigid spin reading at
frame a reads its two neighbours) and on at most one named parameter block. So the Jacobian is
block-banded, and colouring the columns by (frame mod 3, step coordinate) plus (index inside a
parameter block) lets ``3 n_t + max block size``
forward-mode products (``torch.func.jvp`` under ``vmap``) recover it exactly, whatever the
number of frames: the cost grows linearly with the motion's length. The rows of one frame's
transforms, mass points or quaternions (mass displacement, DOF velocity, closeness to the sketch,
contacts, ground clearances, quaternion norms, ball limits: 97% of the rows) need no colours: they follow
from each frame's own derivatives, which come first, from the joint axes.

Steps live in the tangent space (:class:`StepSpace`): quaternion joints move by rotation vectors
(3 numbers instead of 4, unit length kept exactly), every other variable by addition. The seeds
of the forward-mode products are the tangent directions themselves, so the products give the
Jacobian in step coordinates directly (43 instead of 51 per frame for the human: 15% fewer
products, and no sparse chain-rule product afterwards).
"""
from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
import torch

from ..problem import Keyframe, Problem, evaluate, term_sizes
from ..problem.terms import rows_at
from ..problem.torch_eval import spin_constants, spin_parts
from ..kinematics import (LevelStates, Moments, mass_moments, mass_points, moment_tangents,
                          tables, world_states_by_level)
from ..kinematics.axes import CoordinateAxes
from ..kinematics.rotations import cross, matmul_cm
from ..kinematics.dual import is_transformed
from ..problem.terms import (BallLimit, CenterOfPressure, ContactPoint, CurveEnd, CurveShape, FlightAngularMomentum, FlightCOM, FlightMomentum,
                             FlightSpin,
                             GroundClearance, GroundMomentum, QuaternionNorm, SegmentRotation)
from ..rotations import quat_multiply

# Objective terms made of per-frame features F_t (of one frame's pose only): 'pair' terms are
# the differences F_{t+1} - F_t of consecutive frames, 'unary' terms F_t itself. Their Jacobian
# rows follow from the per-frame derivatives (G_t = dF_t), so they stay out of the coloured
# products (mass displacement alone is 212 of the human's 383 rows per frame); so do the
# contacts, clearances, quaternion norms and ball limits (:meth:`Residuals._split_separable`).
SEPARABLE = {"mass_displacement": "unary", "dof_velocity": "pair", "sketch": "unary"}
# Frames a coupled row may touch: a - 1 .. a + 1 around its anchor a (the interval momentum
# a..a+1; a flight's FlightSpin rows at a); the columns are coloured by frame mod WINDOW, and the
# Gauss-Newton matrix couples frames t-2..t+2. (At 2, two-frame rows only, the broad jump's
# unchanged problem solved in 1 / 1.17 of the time.)
WINDOW = 3
# frames per chunk of the Gauss-Newton products, which then stay in cache (one pass over the 585
# frames of 16 broad jumps took twice as long)
FRAME_CHUNK = 64


class _Tangents(NamedTuple):
    """What :meth:`Residuals._frame_tangents` gives the rows' derivatives."""
    X: torch.Tensor          # (3, 4, B, T) body transforms, level order
    Y: torch.Tensor          # (3, 4, B, T) their mass points
    W: torch.Tensor          # (n_t, 3, T) each step coordinate's world axis
    O: torch.Tensor          # (n_t, 3, T) and centre
    dYp: torch.Tensor        # (3, 4, P, T) the mass points' derivatives per moving pair


class StepSpace:
    """Step coordinates of z: per frame the ``lin`` coordinates of q (moved by addition), then 3
    per quaternion joint (a rotation vector w, q <- q * exp(w / 2)); the parameters last.
    Frame-major, so coordinate i of the step belongs to frame i // n_t (parameters: -1)."""

    def __init__(self, problem: Problem):
        T, n = problem.q_sketch.shape
        self.T, self.n = T, n
        qc = tables(problem.character).quat_cols.numpy()                     # (J, 4)
        is_quat = np.zeros(n, bool)
        is_quat[qc.reshape(-1)] = True
        self.lin = np.flatnonzero(~is_quat)
        L, J = len(self.lin), len(qc)
        self.nt = L + 3 * J
        self.nqt = T * self.nt
        self.n_params = problem.n_params
        self.Nt = self.nqt + self.n_params
        f = np.arange(T)[:, None]
        nq = T * n
        self.keep_z = np.concatenate([(f * n + self.lin).reshape(-1), nq + np.arange(self.n_params)])
        self.keep_s = np.concatenate([(f * self.nt + np.arange(L)).reshape(-1), self.nqt + np.arange(self.n_params)])
        self.quat_z = (f[:, :, None] * n + qc[None]).reshape(-1, 4)              # (T J, 4)
        self.quat_s = (f[:, :, None] * self.nt + L + 3 * np.arange(J)[None, :, None]
                       + np.arange(3)).reshape(-1, 3)                             # (T J, 3)
        self.frame = np.concatenate([np.repeat(np.arange(T), self.nt), np.full(self.n_params, -1)])
        lo = np.concatenate([np.tile(problem.lower, T), np.full(self.n_params, -np.inf)])
        hi = np.concatenate([np.tile(problem.upper, T), np.full(self.n_params, np.inf)])
        self.z_lo, self.z_hi = lo, hi
        self.lo, self.hi = np.full(self.Nt, -np.inf), np.full(self.Nt, np.inf)
        self.lo[self.keep_s], self.hi[self.keep_s] = lo[self.keep_z], hi[self.keep_z]

    def start(self, z: np.ndarray) -> np.ndarray:
        """z clipped to the bounds, quaternions normalized."""
        z = np.clip(z, self.z_lo, self.z_hi)
        qs = z[self.quat_z]
        z[self.quat_z] = qs / np.linalg.norm(qs, axis=1, keepdims=True)
        return z

    def basis(self, z: np.ndarray) -> np.ndarray:
        """(T J, 4, 3): E(q) = d(q * (0, w / 2)) / dw for every quaternion of z."""
        w, x, y, zz = z[self.quat_z].T
        return 0.5 * np.stack([np.stack([-x, -y, -zz], 1), np.stack([w, -zz, y], 1),
                               np.stack([zz, w, -x], 1), np.stack([-y, x, w], 1)], 1)

    def P(self, z: np.ndarray) -> sp.csr_matrix:
        """The tangent map (N x N_t): identity on the ``lin`` coordinates and the parameters,
        :meth:`basis` blocks on the quaternions (for tests and dense cross-checks)."""
        E = self.basis(z)
        rows = np.concatenate([self.keep_z, np.repeat(self.quat_z, 3, axis=1).reshape(-1)])
        cols = np.concatenate([self.keep_s, np.tile(self.quat_s, (1, 4)).reshape(-1)])
        vals = np.concatenate([np.ones(len(self.keep_z)), E.reshape(-1)])
        return sp.csr_matrix((vals, (rows, cols)), shape=(len(self.z_lo), self.Nt))

    def box(self, z: np.ndarray):
        """Per step coordinate, how far it may move down / up before a bound."""
        down, up = self.lo.copy(), self.hi.copy()
        down[self.keep_s] -= z[self.keep_z]
        up[self.keep_s] -= z[self.keep_z]
        return down, up

    def retract(self, z: np.ndarray, d: np.ndarray) -> np.ndarray:
        """z moved by the step d (clipped to the bounds, quaternions kept unit)."""
        out = z.copy()
        out[self.keep_z] = np.clip(z[self.keep_z] + d[self.keep_s], self.z_lo[self.keep_z], self.z_hi[self.keep_z])
        v = d[self.quat_s]
        ang = np.linalg.norm(v, axis=1)
        half = 0.5 * ang
        sinc = np.where(ang > 1e-12, np.sin(half) / np.where(ang > 1e-12, ang, 1.0), 0.5)
        e = np.concatenate([np.cos(half)[:, None], sinc[:, None] * v], axis=1)      # exp(v / 2)
        prod = quat_multiply(z[self.quat_z], e)
        out[self.quat_z] = prod / np.linalg.norm(prod, axis=1, keepdims=True)
        return out


class Residuals:
    """z -> (c, g, r): scaled equalities (== 0), scaled inequalities (>= 0), objective residuals
    (objective = |r|^2), for ``problem``; :meth:`jacobian` linearizes all three in step space."""

    def __init__(self, problem: Problem):
        self.problem = pb = problem
        self.T, self.n = pb.q_sketch.shape
        if self.T < 3:
            raise ValueError(f"a spacetime problem needs at least 3 frames, got {self.T}")
        self.nq = self.T * self.n
        self.N = self.nq + pb.n_params
        self.space = StepSpace(pb)
        self.eq_sizes, self.ineq_sizes, self.obj_sizes = term_sizes(pb)
        self.eq_scale = torch.as_tensor(pb.row_scales(self.eq_sizes))
        self.ineq_scale = torch.as_tensor(pb.inequality_scales(self.ineq_sizes))
        self.me, self.mi = int(sum(self.eq_sizes.values())), int(sum(self.ineq_sizes.values()))
        self.mo = int(sum(self.obj_sizes.values()))
        self.m = self.me + self.mi + self.mo
        self.row_scale = torch.cat([1.0 / self.eq_scale.reshape(-1), 1.0 / self.ineq_scale.reshape(-1),
                                    torch.ones(self.mo, dtype=torch.float64)])
        self._split_separable()
        self._split_spins()
        # the frames whose rotations the coupled turn terms read (None: no such term)
        turns = [t for t in [*self._pushed.equalities, *self._pushed.inequalities, *self._pushed.objectives]
                 if isinstance(t, SegmentRotation)]
        held = set()
        for t in turns:                   # a turn over interval a: frames a, a + 1
            at = np.asarray(rows_at(t))
            held.update(at.tolist() + (at + 1).tolist())
        self._rotations = torch.as_tensor(sorted(held), dtype=torch.long) if turns else None
        self._step_axes()
        self._build_pattern()
        # the last few points evaluated (z, transforms, mass points, unscaled rows): the solver
        # linearizes at the trial it accepts, whose forward kinematics and separable rows are then
        # known
        self._recent: list[tuple] = []

    def _split_spins(self):
        """The coupled rows whose Jacobian the forward-mode products push through the mass
        points' moments (``_pushed``), apart from the :class:`FlightSpin` rows, which read every
        body's rotation at three frames: theirs come from each body's derivatives along the
        world axes (:meth:`_spin_jacobian`, nine products per term instead of one per colour).
        ``_spin_at``: per spin term, its rows' positions among the coupled rows."""
        c = self._coupled
        sizes = {**self.eq_sizes, **self.ineq_sizes, **self.obj_sizes}
        self._spins, start, pushed_pos = [], 0, []
        for t in [*c.equalities, *c.inequalities, *c.objectives]:
            rows = np.arange(start, start + sizes[t.name])
            if isinstance(t, FlightSpin):
                self._spins.append((t, rows))
            else:
                pushed_pos.append(rows)
            start += sizes[t.name]
        self._pushed_at = np.concatenate(pushed_pos) if pushed_pos else np.zeros(0, np.int64)
        self._pushed = replace(c, equalities=[t for t in c.equalities if not isinstance(t, FlightSpin)])

    def _spin_jacobian(self, t: FlightSpin, R: torch.Tensor, W: torch.Tensor):
        """A :class:`FlightSpin` term's rows (unscaled) and their compressed Jacobian columns
        (n_colours, rows) from the bodies' rotations R (3, 3, B, T, level order) and each step
        coordinate's world axis W (n_t, 3, T): each body's share of the rows is differentiated
        along the three world axes at each of the row's three frames (all bodies at once, each
        share reading its own body only), then a coordinate's derivative is the sum over the
        bodies it turns of its axis against those."""
        pb, nt = self.problem, self.space.nt
        f, cov, inertia = spin_constants(pb, t)
        Rs = tuple(R[..., f + k] for k in (-1, 0, 1))                       # (3, 3, B, F)
        parts = lambda *r: spin_parts(*r, cov, inertia, pb.fps, r[0])      # noqa: E731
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
        turns = self._moves * (~self._axis_trans)[:, None].to(R.dtype)     # (n_t, B)
        F = len(f)
        JV = torch.zeros(self.n_colours, F * 3, dtype=R.dtype)
        rows = (torch.arange(F)[:, None] * 3 + torch.arange(3)).reshape(1, F, 3)
        for s in range(3):
            fr = f + s - 1
            d = torch.einsum("kb,arbf,kaf->kfr", turns, G[s], W[:, :, fr])   # (n_t, F, 3)
            colour = ((fr % WINDOW) * nt)[None, :, None] + torch.arange(nt)[:, None, None]
            JV.index_put_((colour.expand(nt, F, 3), rows.expand(nt, F, 3)), d, accumulate=True)
        return values, JV

    def _step_axes(self):
        """Per step coordinate: its column of the character's :class:`CoordinateAxes`, whether
        it translates, and which bodies (level order) it moves (n_t, 1, 1, B, 1)."""
        ch, sp_ = self.problem.character, self.space
        self._axes = ax = CoordinateAxes(ch)
        of_q = {int(a) + i: int(b) + i for a, b in ax.trans for i in range(3)}
        of_q.update({int(a): int(b) for a, b in zip(ax.es, ax.ed)})
        of_quat = {int(a): int(b) for a, b in zip(ax.qs, ax.qd)}
        missing = [ch.dof_names[c] for c in sp_.lin if int(c) not in of_q]
        if missing:
            raise NotImplementedError(f"no joint axis for the coordinates {missing}")
        cols = [of_q[int(c)] for c in sp_.lin]
        cols += [of_quat[int(j[0])] + i for j in tables(ch).quat_cols.numpy() for i in range(3)]
        self._axis_cols = torch.as_tensor(cols)
        self._axis_trans = ax.is_trans[self._axis_cols]
        level_body = np.empty(ch.n_bodies, np.int64)
        level_body[tables(ch).perm.numpy()] = np.arange(ch.n_bodies)
        moved = ch.ancestry[level_body][:, ax.body.numpy()[cols]].T          # (nt, B level)
        # the (coordinate, body) pairs that move: 30% of all for the human (a knee moves three
        # bodies of eighteen)
        pk, pb = np.nonzero(moved)
        self._moved = (torch.as_tensor(pk), torch.as_tensor(pb), self._axis_trans[torch.as_tensor(pk)])
        self._moves = torch.as_tensor(moved.astype(np.float64))
        self._root_mass = tables(ch).mass_factors[3, 0].to(torch.float64)    # (B, 1): sqrt(m) per body

    def _split_separable(self):
        """The per-frame terms apart from the rest ('coupled'): the :data:`SEPARABLE` objectives
        and the equality / inequality rows of one frame's transforms or quaternions (contacts,
        ground clearances, quaternion norms, ball limits: 90% of the broad jump's constraint rows); two
        sub-problems, the coupled rows' positions in [c; g; r] (``_c_rows``, ``_s_rows`` those of
        the separate sub-problem's [c; g; r]) and per separable block (kind, its rows, the terms,
        the frames its rows sit on: None for every frame in order)."""
        pb = self.problem
        per_frame = (ContactPoint, GroundClearance, QuaternionNorm, BallLimit)
        sep_e = [t for t in pb.equalities if isinstance(t, per_frame)]
        sep_i = [t for t in pb.inequalities if isinstance(t, per_frame)]
        sep_o = [o for o in pb.objectives if getattr(o, "kind", None) in SEPARABLE]
        ids = {id(t) for t in sep_e + sep_i + sep_o}
        self._coupled = replace(pb, equalities=[t for t in pb.equalities if id(t) not in ids],
                                inequalities=[t for t in pb.inequalities if id(t) not in ids],
                                objectives=[o for o in pb.objectives if id(o) not in ids])
        self._separate = replace(pb, equalities=sep_e, inequalities=sep_i, objectives=sep_o)
        where, start = {}, 0                                   # term -> its rows in [c; g; r]
        for t, size in zip([*pb.equalities, *pb.inequalities, *pb.objectives],
                           [*self.eq_sizes.values(), *self.ineq_sizes.values(), *self.obj_sizes.values()]):
            where[id(t)] = np.arange(start, start + size)
            start += size
        cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0, np.int64)  # noqa: E731
        self._s_rows = cat([where[id(t)] for t in sep_e + sep_i + sep_o])
        self._c_rows = np.setdiff1d(np.arange(self.m), self._s_rows)     # ascending: the coupled order
        self.mc = len(self._c_rows)
        # the separable blocks in three groups, each linearized as one batch of per-frame
        # products (the Gauss-Newton matrix from ten blocks, many of them a few rows per frame,
        # took 11 ms on the broad jump): the constraints on single frames, the objectives on
        # single frames, the objectives on pairs of frames. A group's rows are a table (frames,
        # K) of rows of [c; g; r], ``m`` where a frame has fewer (the contacts: each frame holds
        # as many row triples as its busiest one)
        T, sentinel = self.T, self.m
        unary_c: list = []
        contacts = [t for t in sep_e if isinstance(t, ContactPoint)]
        if contacts:
            sizes = [len(t.frames) for t in contacts]
            perm = tables(pb.character).perm.numpy()
            self._contact_level = torch.as_tensor(np.repeat([perm[t.body] for t in contacts], sizes))
            self._contact_local = torch.as_tensor(np.repeat([(*t.local, 1.0) for t in contacts], sizes, axis=0))
            frames = np.concatenate([t.frames for t in contacts]).astype(np.int64)
            rows = cat([where[id(t)] for t in contacts])
            order = np.argsort(frames, kind="stable")
            rank = np.empty(len(frames), np.int64)
            rank[order] = np.arange(len(frames)) - np.searchsorted(frames[order], frames[order])
            self._contact_per = per = int(rank.max()) + 1
            self._contact_frames = torch.as_tensor(frames)
            self._contact_rank = torch.as_tensor(rank)                      # (R,) slot in its frame
            table = np.full((T * per, 3), sentinel, np.int64)
            table[frames * per + rank] = rows.reshape(-1, 3)
            unary_c.append(("contacts", rows, table.reshape(T, 3 * per)))
        clear = [t for t in sep_i if isinstance(t, GroundClearance)]
        if clear:                               # all sole points as one block: (T, points)
            perm = tables(pb.character).perm.numpy()
            self._clear_level = torch.as_tensor(np.concatenate([[perm[t.body]] * len(t.points) for t in clear]))
            self._clear_points = torch.as_tensor(np.concatenate([np.c_[np.asarray(t.points, float), np.ones(len(t.points))]
                                                                 for t in clear]))
            table = np.concatenate([where[id(t)].reshape(T, -1) for t in clear], axis=1)
            unary_c.append(("clearances", table.reshape(-1), table))
        for t in sep_e + sep_i:
            if not isinstance(t, (ContactPoint, GroundClearance)):
                unary_c.append((t, where[id(t)], where[id(t)].reshape(T, -1)))
        # the ball limits' rows, coefficients and step coordinates, for :meth:`curvature`
        self._ball = None
        for t in sep_i:
            if isinstance(t, BallLimit):
                qc = tables(pb.character).quat_cols.numpy()
                j = np.array([int(np.flatnonzero(qc[:, 0] == c)[0]) for c in t.cols])
                self._ball = (where[id(t)], t.coefficients()[0], len(self.space.lin) + 3 * j, qc[j])
        unary_o = [(o, where[id(o)], where[id(o)].reshape(T, -1)) for o in sep_o if SEPARABLE[o.kind] == "unary"]
        pair_o = [(o, where[id(o)], where[id(o)].reshape(T - 1, -1)) for o in sep_o if SEPARABLE[o.kind] == "pair"]
        # (kind, [(block, its rows, its width in the table)], row table (F, K), the same as a tensor)
        self._groups = []
        for kind, g in (("unary", unary_c), ("unary", unary_o), ("pair", pair_o)):
            if g:
                table = np.concatenate([tb for *_, tb in g], axis=1)
                self._groups.append((kind, [(o, r, tb.shape[1]) for o, r, tb in g], table, torch.as_tensor(table)))

    # -- evaluation ---------------------------------------------------------------------------
    def split_z(self, z: torch.Tensor):
        return z[:self.nq].reshape(self.T, self.n), z[self.nq:]

    def join(self, q, params) -> torch.Tensor:
        return torch.cat([torch.as_tensor(q, dtype=torch.float64).reshape(-1),
                          torch.as_tensor(params, dtype=torch.float64).reshape(-1)])

    def __call__(self, z: torch.Tensor, states: LevelStates | None = None) -> torch.Tensor:
        """All rows, [c; g; r] (``states``: the body transforms at z's poses, if known)."""
        if states is not None or z.requires_grad or is_transformed(z):      # (differentiated: no memo)
            return self.unscaled(z, states) * self.row_scale
        X = world_states_by_level(self.problem.character, z[:self.nq].reshape(self.T, self.n)).X
        Y = mass_points(self.problem.character, X)
        rows = self.unscaled(z, LevelStates(X), Y)
        self._recent = [(z.numpy().copy(), X, Y, rows)] + self._recent[:2]
        return rows * self.row_scale

    def many(self, zs: list) -> list[torch.Tensor]:
        """:meth:`__call__` at several points, their forward kinematics and mass points as one
        batch of frames: the solver's trial step and its midpoint (for the geodesic
        acceleration). Two broad-jump points 3.4 ms against 3.75 one by one; whole broad-jump
        syntheses 2.32-2.42 s against 2.47-2.62 evaluating them apart (three alternations)."""
        ch, T = self.problem.character, self.T
        zs = [torch.as_tensor(z) for z in zs]
        X = world_states_by_level(ch, torch.cat([z[:self.nq].reshape(T, self.n) for z in zs])).X
        Y = mass_points(ch, X)
        out = []
        for i, z in enumerate(zs):
            Xi, Yi = X[..., i * T:(i + 1) * T].contiguous(), Y[..., i * T:(i + 1) * T].contiguous()
            rows = self.unscaled(z, LevelStates(Xi), Yi)
            self._recent = [(z.numpy().copy(), Xi, Yi, rows)] + self._recent[:2]
            out.append(rows * self.row_scale)
        return out

    def _evaluated(self, z: torch.Tensor):
        """(transforms, mass points, unscaled rows) of z if it is among the recent points, else None."""
        zn = z.numpy()
        return next((hit[1:] for hit in self._recent if np.array_equal(hit[0], zn)), None)

    def unscaled(self, z: torch.Tensor, states: LevelStates | None = None, points=None) -> torch.Tensor:
        """The rows in the terms' own units (the Jacobian scales them outside forward mode,
        where a product with the plain scale vector is a native op)."""
        return _rows(self.problem, z, states, points)

    def split(self, v):
        return v[:self.me], v[self.me:self.me + self.mi], v[self.me + self.mi:]

    def max_violation(self, values) -> dict[str, float]:
        """:meth:`Evaluation.max_violation` (per kind, in the terms' own units) from the scaled
        rows ``values`` of :meth:`__call__`, without evaluating the problem again."""
        c, g, _ = self.split(np.asarray(values))
        out: dict[str, float] = {}
        for rows, scale, sizes, f in ((c, self.eq_scale, self.eq_sizes, np.abs),
                                      (g, self.ineq_scale, self.ineq_sizes, lambda x: np.maximum(-x, 0.0))):
            raw = f(rows * scale.numpy())
            start = 0
            for name, size in sizes.items():
                kind = name.split(":")[0]
                out[kind] = max(out.get(kind, 0.0), float(raw[start:start + size].max(initial=0.0)))
                start += size
        return out

    def seeds(self, z: np.ndarray) -> torch.Tensor:
        """(colours, N): each colour's tangent direction at z, in z coordinates; one buffer,
        overwritten by the next call (only the quaternions' entries change with z; a copy of the
        2.4 MB for each Jacobian was 0.4 ms of it)."""
        E = torch.as_tensor(self.space.basis(z))                          # (T J, 4, 3)
        self._seeds[self._quat_colour, self._quat_col] = E.permute(0, 2, 1).reshape(-1)
        return self._seeds

    def jacobian(self, z) -> "Linearization":
        """Values at z and the exact Jacobian in step space.

        A frame's body transforms and mass points depend on that frame's pose only: their
        derivatives along each step coordinate of that frame come first, from the joint axes
        (:meth:`_frame_tangents`), and give the separable terms' rows directly; summed into the
        moments of the mass points and masked to each colour's frames they are handed to the
        products of the coupled terms (which couple neighbouring frames), compressed to one
        column per colour."""
        z = torch.as_tensor(z, dtype=torch.float64)
        seeds = self.seeds(z.numpy())
        nt, T, ch = self.space.nt, self.T, self.problem.character
        q = z[:self.nq].reshape(T, self.n)
        dirs = seeds[:WINDOW * nt, :self.nq].reshape(WINDOW, nt, T, self.n).sum(0)   # (nt, T, n), all frames
        known = self._evaluated(z)
        tan = self._frame_tangents(q, *(known[:2] if known else ()))
        X, Y = tan.X, tan.Y
        # the moments of the mass points along step coordinate k of each frame's own pose, split
        # by the frame that moves (pairs: two): each moving (coordinate, body) pair's share, summed
        pk = self._moved[0]
        dM = [X.new_zeros(nt, *d.shape[:1], d.shape[2]).index_add_(0, pk, d.transpose(0, 1))
              for d in moment_tangents(ch, Y, tan.dYp, self._moved[1])]
        frames = [np.arange(T), np.arange(T - 1), np.arange(1, T)]

        def by_colour(*parts):
            """Colour r nt + k moves step coordinate k on the frames t = r (mod WINDOW): each
            part (tangent (nt, ..., F), the frames its last axis comes from) masked to them."""
            out = 0.0
            for d, f in parts:
                m = self._frame_mask[:, f].reshape(WINDOW, 1, *[1] * (d.ndim - 2), len(f))
                out = out + m * d[None]
            out = out.reshape(WINDOW * nt, *out.shape[2:])
            return torch.cat([out, out.new_zeros(self.n_colours - WINDOW * nt, *out.shape[1:])])

        vM = (by_colour((dM[0], frames[0])), by_colour((dM[1], frames[1]), (dM[2], frames[2])))
        primal = tuple(mass_moments(ch, Y))[:2]
        held = None
        if self._rotations is not None:   # the bodies' rotations at the frames the turn terms read
            held = self._rotations
            Rh = X[:, :3][..., held]
            primal += (Rh,)
            vM += (by_colour((self._rotation_tangents(Rh, tan.W[..., held]), held.numpy())),)
        # the coupled terms read the mass points' moments (and rotations) and z only (the
        # transforms' rows are separable)
        none = LevelStates(X[:, :, :0], perm=torch.full((ch.n_bodies,), -1, dtype=torch.long))
        f = lambda zz, MM: _rows(self._pushed, zz, none, moments=Moments(*MM, R_frames=held))  # noqa: E731

        def push(vz, vM):
            return torch.func.jvp(f, (z, primal), (vz, vM))

        vals_c, JV = torch.func.vmap(push, out_dims=(None, 0))(seeds, vM)
        if self._spins:
            vals_p, JV_p = vals_c, JV
            vals_c, JV = vals_p.new_empty(self.mc), JV_p.new_empty(self.n_colours, self.mc)
            vals_c[self._pushed_at], JV[:, self._pushed_at] = vals_p, JV_p
            for t, at in self._spins:
                vals_c[at], JV[:, at] = self._spin_jacobian(t, X[:, :3], tan.W)
        values = torch.empty(self.m, dtype=torch.float64)
        values[self._c_rows] = vals_c
        values[self._s_rows] = known[2][self._s_rows] if known else _rows(self._separate, z, LevelStates(X), Y)
        scale = self.row_scale.numpy()
        groups = []
        for kind, blocks, _, table in self._groups:       # each block's G written into its group's
            G, at = X.new_empty(T, nt, table.shape[1]), 0
            for o, rows, width in blocks:
                self._features(o, q, tan, dirs, scale[rows], G[:, :, at:at + width])
                at += width
            groups.append((kind, table, G))
        return Linearization(self, values * self.row_scale, JV * self.row_scale[self._c_rows], groups)

    def _rotation_tangents(self, R: torch.Tensor, W: torch.Tensor) -> torch.Tensor:
        """(n_t, 3, 3, B, T): the bodies' world rotations R (3, 3, B, T, level order) moved along
        each step coordinate of their frame: ``[W]x R`` for a rotation about the world axis W
        that moves the body, 0 otherwise."""
        zero = torch.zeros_like(W[:, 0])
        w1, w2, w3 = W.unbind(1)
        Wx = torch.stack([torch.stack([zero, -w3, w2], 1), torch.stack([w3, zero, -w1], 1),
                          torch.stack([-w2, w1, zero], 1)], 1)                  # (n_t, 3, 3, T)
        dR = torch.einsum("kiat,ajbt->kijbt", Wx, R)
        turns = self._moves * (~self._axis_trans)[:, None].to(R.dtype)       # (n_t, B)
        return dR * turns[:, None, None, :, None]

    def _frame_tangents(self, q: torch.Tensor, X: torch.Tensor | None = None, Y: torch.Tensor | None = None):
        """Body transforms X and mass points Y (3, 4, B, T, level order) at poses q, each step
        coordinate's world axis W and centre O (n_t, 3, T) at each frame, and the derivatives of
        the mass points dYp (3, 4, P, T) along it for the P (coordinate, body) pairs it moves
        (``_moved``): a rotation about W through O moves a body's frame by W x [R | p - O], so its
        mass points Y = X F by W x Y - (W x O) F[3] (F's homogeneous row is (sqrt(m), 0, 0, 0)),
        a translation by W F[3] (the IK's screws,
        :class:`~sketchmotion.kinematics.axes.CoordinateAxes`; the forward-mode product through
        the kinematics cost 5x more)."""
        ch = self.problem.character
        if X is None:
            X = world_states_by_level(ch, q).X
            Y = mass_points(ch, X)
        Xb = X[:, :, tables(ch).perm]                                       # body order
        W, O = self._axes.world_axes(q, Xb[:, :3].permute(3, 2, 0, 1), Xb[:, 3].permute(2, 1, 0))
        W, O = W[:, self._axis_cols].permute(1, 2, 0), O[:, self._axis_cols].permute(1, 2, 0)   # (nt, 3, T)
        pk, pb, tr = self._moved                                            # the moving pairs
        Wp, Op = W[pk].permute(1, 0, 2), O[pk].permute(1, 0, 2)              # (3, P, T)
        root_m = self._root_mass[pb]                                        # (P, 1)
        dYp = cross(Wp[:, None], Y[:, :, pb], 0)                            # (3, 4, P, T)
        dYp[:, 0] -= cross(Wp, Op, 0) * root_m
        dYp[:, :, tr] = 0.0
        dYp[:, 0, tr] = Wp[:, tr] * root_m[tr]
        return _Tangents(X, Y, W, O, dYp)

    def _point_tangents(self, tan: "_Tangents", p: torch.Tensor, bodies: torch.Tensor, frames: torch.Tensor | None,
                        axis: int | None = None):
        """(n_t, 3, R): the derivatives of world points p (3, R) fixed on the bodies ``bodies``
        (level positions) at the frames ``frames`` along each step coordinate of that frame:
        W x (p - O) for a rotation, W for a translation, 0 where the coordinate does not move
        the body; with ``frames`` None, p (3, T, R) holds the points at every frame (n_t, 3, T,
        R); with ``axis``, only that component (the axis of size 3 dropped)."""
        if frames is None:
            W, O = tan.W[..., None], tan.O[..., None]
        else:
            W, O = tan.W[:, :, frames], tan.O[:, :, frames]
        r = p[None] - O
        if axis is None:
            turn = cross(W, r, 1)
        else:
            i, j = (axis + 1) % 3, (axis + 2) % 3
            turn = W[:, i] * r[:, j] - W[:, j] * r[:, i]
            W = W[:, axis]
        d = torch.where(self._axis_trans.reshape(-1, *[1] * (turn.ndim - 1)), W, turn)
        moves = self._moves[:, bodies]                                      # (n_t, R)
        return d * moves.reshape(len(moves), *[1] * (d.ndim - 2), -1)

    def _features(self, o, q, tan: "_Tangents", dirs, scale, out: torch.Tensor):
        """Writes into ``out`` (T, n_t, K) the derivative of a separable block's K features on
        each frame along each step coordinate of that frame, weight and row ``scale`` included.
        ``o``: the objective, the per-frame constraint term, 'contacts' (every contact's row
        triples, padded to the same number on every frame: ``_contact_rank``) or 'clearances'
        (every sole point's height); ``tan`` the frames' tangents (:meth:`_frame_tangents`),
        dirs (n_t, T, n) the step coordinates' directions in q."""
        T, ch = self.T, self.problem.character
        if isinstance(o, str) and o == "contacts":      # d(X_body(t) [local; 1]) per row triple
            level, f = self._contact_level, self._contact_frames
            p = torch.einsum("iar,ra->ir", tan.X[:, :, level, f], self._contact_local)
            G = self._point_tangents(tan, p, level, f).permute(2, 0, 1) * torch.as_tensor(scale).reshape(-1, 1, 3)
            out.zero_()
            out.unflatten(2, (self._contact_per, 3))[f, :, self._contact_rank] = G
            return
        if isinstance(o, str) and o == "clearances":   # heights of the sole points, (T, nt, K)
            level = self._clear_level
            p = torch.einsum("iakt,ka->itk", tan.X[:, :, level], self._clear_points)      # (3, T, K)
            G = self._point_tangents(tan, p, level, None, axis=1).transpose(0, 1)          # (T, nt, K)
        elif isinstance(o, QuaternionNorm):     # d |q_j|^2 = 2 q_j . dq_j
            cols = tables(ch).quat_cols
            G = 2.0 * torch.einsum("tjc,ktjc->tkj", q[:, cols], dirs[:, :, cols])
        elif isinstance(o, BallLimit):          # d (a w^2 - b) = 2 a w dw
            cols, a = list(o.cols), torch.as_tensor(o.coefficients()[0])
            G = torch.einsum("tj,ktj->tkj", 2.0 * a * q[:, cols], dirs[:, :, cols])
        else:
            w = float(np.sqrt(o.weight))
            if o.kind == "mass_displacement":      # the layout of displacement_residuals: (3, 4, B) per frame
                pk, pb, _ = self._moved
                out.zero_()
                # (the weight on the moving pairs only)
                out.unflatten(2, (3, 4, tan.Y.shape[2]))[:, pk, :, :, pb] = (w * tan.dYp).permute(2, 3, 0, 1)
                return
            dofs = list(o.dofs)                     # dof_velocity, sketch: q[:, dofs]
            G = (dirs if dofs == list(range(self.n)) else dirs[:, :, dofs]).transpose(0, 1)
            if w == 1.0:
                out.copy_(G)
            else:
                torch.mul(G, w, out=out)
            return
        torch.mul(G, torch.as_tensor(scale).reshape(T, 1, G.shape[2]), out=out)

    def curvature(self, z: np.ndarray, coef: np.ndarray) -> torch.Tensor | None:
        """Second-order part of a Gauss-Newton model that the Jacobian misses where it matters:
        sum over the ball-limit rows of ``coef`` (per row of [c; g; r]: weight times residual,
        negative on the active ones) times the row's Hessian, as diagonal frame blocks (T, n_t,
        n_t); None without limits or active rows. A limit a w^2 - b of the quaternion (w, v)
        moved by q exp(d / 2) has the Hessian (a / 2)(v v^T - w^2 I) in d: a cone is round, and
        a step that slides along its boundary leaves it at second order (the straight steps'
        zigzag along an active spine limit crawled: the short jump's tight solve was still
        falling after 200 steps). Its positive semidefinite part is kept: (a / 2) |coef| (w^2
        across the rotation axis, max(cos th, 0) along it)."""
        if self._ball is None:
            return None
        rows, a, offs, qcols = self._ball
        c = np.minimum(np.asarray(coef)[rows] * self.row_scale.numpy()[rows], 0.0).reshape(self.T, len(a))
        if not c.any():
            return None
        u = z[:self.nq].reshape(self.T, self.n)[:, qcols]                    # (T, J, 4)
        u = u / np.linalg.norm(u, axis=-1, keepdims=True)
        w2, v = u[..., 0] ** 2, u[..., 1:]
        s2 = np.maximum((v * v).sum(-1), 1e-300)
        vv = v[..., :, None] * v[..., None, :] / s2[..., None, None]        # the axis' projector
        blk = (-0.5 * c * a)[..., None, None] * (w2[..., None, None] * (np.eye(3) - vv)
                                                   + np.maximum(w2 - s2, 0.0)[..., None, None] * vv)
        out = np.zeros((self.T, self.space.nt, self.space.nt))
        idx = offs[:, None] + np.arange(3)                                   # (J, 3) step coordinates
        out[:, idx[:, :, None], idx[:, None, :]] += blk
        return torch.as_tensor(out)

    # -- sparsity ---------------------------------------------------------------------------------
    def _row_layout(self):
        """Per coupled row: anchor frame (-1: the row depends on parameters only) and parameter
        block (offset, size) or (-1, 0), in the coupled problem's [c; g; r] order."""
        pb = self._coupled
        anchors, poff, psize = [], [], []

        def add(frames, per_frame, param=None):
            a = np.repeat(np.asarray(frames, dtype=np.int64), per_frame)
            anchors.append(a)
            off, size = pb.params[param] if param else (-1, 0)
            poff.append(np.full(len(a), off))
            psize.append(np.full(len(a), size))

        # (contacts, clearances, quaternion norms and ball limits are separable: not among these rows)
        for t in pb.equalities:
            if isinstance(t, Keyframe):
                add(t.frames, 1)
            elif isinstance(t, FlightCOM):
                add(t.frames, 3, t.param)
            elif isinstance(t, (FlightMomentum, FlightAngularMomentum, GroundMomentum)):
                add(t.intervals, 3, t.param)      # interval a: frames a, a + 1, inside a's window
            elif isinstance(t, FlightSpin):
                add(t.frames, 3)                  # frame a: frames a - 1, a, a + 1
            elif isinstance(t, CurveEnd):
                add([-1] * 3, 1, t.param)         # parameters only: no frame
            else:
                raise NotImplementedError(f"no sparsity layout for the equality term {type(t).__name__}")
        for t in pb.inequalities:
            if isinstance(t, CurveShape):
                add([-1] * 9, 1, t.param)      # parameters only: no frame
            elif isinstance(t, CenterOfPressure):
                add(t.intervals, 5, t.linear)       # the interval's frames; both curves (one block)
            elif isinstance(t, SegmentRotation):
                add(t.intervals, len(t.bodies))     # interval a: frames a, a + 1
            else:
                raise NotImplementedError(f"no sparsity layout for the inequality term {type(t).__name__}")
        for o in pb.objectives:
            if isinstance(o, Keyframe):
                add(o.frames, 1)
            elif isinstance(o, CurveShape):
                add([-1] * 9, 1, o.param)
            elif isinstance(o, CenterOfPressure):
                add(o.intervals, 5, o.linear)
            elif isinstance(o, SegmentRotation):
                add(o.intervals, len(o.bodies))
            elif o.kind == "static_balance":
                add(o.frames, 2)
            else:
                raise NotImplementedError(f"no sparsity layout for the objective {o.kind!r}")
        cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0, np.int64)  # noqa: E731
        a, po, ps = cat(anchors), cat(poff), cat(psize)
        if len(a) != self.mc:
            raise AssertionError(f"row layout has {len(a)} rows, the evaluator {self.mc}")
        # each parameter row reads the whole block that holds its parameters (the colours and
        # the Gauss-Newton matrix's parameter blocks are laid out per block)
        bo, bs = np.array(self._param_blocks(), np.int64).reshape(-1, 2).T
        has = ps > 0
        k = np.searchsorted(bo, po[has], side="right") - 1
        po[has], ps[has] = bo[k], bs[k]
        return a, po, ps

    def _param_blocks(self) -> list[tuple[int, int]]:
        """The parameter blocks (offset, size) as the rows read them: the problem's, with the
        two curves of a stage that a :class:`CenterOfPressure` term reads together as one."""
        pb = self.problem
        blocks = dict(pb.params.values())
        for t in [*pb.inequalities, *pb.objectives]:
            if isinstance(t, CenterOfPressure):
                (lo, n), (ang, m) = pb.params[t.linear], pb.params[t.angular]
                if ang != lo + n:
                    raise AssertionError(f"{t.name}: its curves' parameters must be neighbours")
                blocks.pop(ang, None)
                blocks[lo] = max(blocks[lo], n + m)
        return sorted(blocks.items())

    def _build_gn_pattern(self, w):
        """Index tables for J^T W J: coupled rows grouped by window start w (padded), and the
        frame blocks each window's colour blocks land in."""
        T = self.T
        counts = np.bincount(w, minlength=T - WINDOW + 1)
        # a window with many rows (the end windows take two frames' rows each) is split into
        # several slots of a common width, so that padding to one width wastes little
        cands = np.unique(np.concatenate([counts[counts > 0], [max(1, int(counts.max()))]]))
        width = int(min(cands, key=lambda c: (c * np.ceil(counts / c).sum(), -c)))
        per = np.maximum(1, np.ceil(counts / width).astype(np.int64))        # slots per window
        first = np.concatenate([[0], np.cumsum(per)])
        order = np.argsort(w, kind="stable")
        start = np.concatenate([[0], np.cumsum(counts)])
        ww = w[order]
        pos = np.arange(self.mc) - start[ww]                                # rank within its window
        pad = np.full((int(first[-1]), width), self.mc, dtype=np.int64)    # index mc = a zero row
        pad[first[ww] + pos // width, pos % width] = order
        self._pad = torch.as_tensor(pad)
        fk = _colour_frames(np.repeat(np.arange(T - WINDOW + 1), per))     # (slots, W) frame of colour k
        blk = fk[:, :, None] * (2 * WINDOW - 1) + (fk[:, None, :] - fk[:, :, None] + WINDOW - 1)  # (f, f'-f+W-1)
        self._blk = torch.as_tensor(blk.reshape(-1))

    def _param_pairs(self):
        """The (parameter block, frame) pairs that rows couple: per parameter row its block, per
        row that depends on frames the pair of each of its window frames."""
        T = self.T
        blocks = self._param_blocks()
        self._boff = np.array([o for o, _ in blocks], np.int64)
        self._bsize = np.array([b for _, b in blocks], np.int64)
        pmax = int(self._bsize.max(initial=0))
        P = self._param_rows
        blk = np.searchsorted(self._boff, self._poff[P])                    # block of each parameter row
        self._pp_block = torch.as_tensor(blk)
        # rows that depend on frames only: a curve-shape row would otherwise couple its stage's
        # parameters to frames 0..2 (fill-in for the LDL)
        self._pq_rows = np.flatnonzero(~self._q_free[P])                   # among the parameter rows
        Q = P[self._pq_rows]
        self._pairs, pair_idx = np.unique(blk[self._pq_rows, None] * T + self._frames[Q], return_inverse=True)
        self._pq_pair = torch.as_tensor(pair_idx.reshape(-1))              # (|Q| W,) pair of (row, k)
        self._h_sizes = (len(self._pairs), len(blocks), pmax)
        self._pq_live = None                                               # (pairs, pmax): see _h_pattern
        self._h = None

    def _h_pattern(self, live: np.ndarray):
        """The Gauss-Newton matrix's pattern for the parameter-frame entries ``live`` (pairs,
        pmax): every entry of the q-q frame blocks and of the parameter blocks, zeros included,
        and the rows (parameter, frame) of ``live``, dense over the frame's coordinates. Returns
        (indices, indptr, take): CSC arrays and, per stored entry, its position in the
        concatenated block stores [q-q (T, 2 W - 1, n, n); parameter-q (pairs, pmax, n); parameter
        blocks (blocks, pmax, pmax)]. A fixed pattern lets the sparse LDL keep its symbolic
        analysis for a whole solve (scipy's products drop the zeros that a weight of 0 leaves)."""
        if self._h is not None and np.array_equal(live, self._pq_live):
            return self._h
        T, n, nqt = self.T, self.space.nt, self.space.nqt
        npairs, nblocks, pmax = self._h_sizes
        boff, bsize = self._boff, self._bsize
        rows, cols, src = [], [], []
        f, o, i, j = np.meshgrid(np.arange(T), np.arange(2 * WINDOW - 1), np.arange(n), np.arange(n), indexing="ij")
        g = f + o - (WINDOW - 1)
        keep = (g >= 0) & (g < T)
        rows.append((f * n + i)[keep])
        cols.append((g * n + j)[keep])
        src.append(np.flatnonzero(keep.reshape(-1)))
        base = T * (2 * WINDOW - 1) * n * n
        pb_, pf = self._pairs // T, self._pairs % T
        k, a, j = np.meshgrid(np.arange(npairs), np.arange(pmax), np.arange(n), indexing="ij")
        keep = live[k, a]
        prow, qcol = (nqt + boff[pb_[k]] + a)[keep], (pf[k] * n + j)[keep]
        flat = base + np.flatnonzero(keep.reshape(-1))
        rows += [prow, qcol]
        cols += [qcol, prow]
        src += [flat, flat]
        base += npairs * pmax * n
        b, a, c = np.meshgrid(np.arange(nblocks), np.arange(pmax), np.arange(pmax), indexing="ij")
        keep = (a < bsize[b]) & (c < bsize[b])
        rows.append((nqt + boff[b] + a)[keep])
        cols.append((nqt + boff[b] + c)[keep])
        src.append(base + np.flatnonzero(keep.reshape(-1)))
        # scipy sorts: the source positions (+1) ride along as the values
        S = sp.csc_matrix((np.concatenate(src) + 1.0, (np.concatenate(rows), np.concatenate(cols))),
                          shape=(self.space.Nt, self.space.Nt))
        S.sort_indices()
        self._pq_live = live.copy()
        self._h = (S.indices, S.indptr, S.data.astype(np.int64) - 1)
        return self._h

    def _build_pattern(self):
        T, n, sp_ = self.T, self.n, self.space
        nt = sp_.nt
        anchor, poff, psize = self._row_layout()
        blocks = self._param_blocks()
        pmax = max([size for _, size in blocks], default=0)
        self.n_colours = WINDOW * nt + pmax
        # seeds: unit vectors for the additive coordinates and the parameters; the quaternion
        # entries (rotation-vector directions) are filled in per point by :meth:`seeds`
        seeds = np.zeros((self.n_colours, self.N))
        f = np.arange(T)
        L = len(sp_.lin)
        for i, c in enumerate(sp_.lin):
            seeds[(f % WINDOW) * nt + i, f * n + c] = 1.0
        for off, size in blocks:
            seeds[WINDOW * nt + np.arange(size), self.nq + off + np.arange(size)] = 1.0
        self._seeds = torch.as_tensor(seeds)
        J = len(sp_.quat_z) // T
        colour = (f % WINDOW)[:, None, None, None] * nt + L + 3 * np.arange(J)[None, :, None, None] \
            + np.arange(3)[None, None, :, None]                             # (T, J, axis, 1)
        col = sp_.quat_z.reshape(T, J, 1, 4)                                 # (T, J, 1, coord)
        colour, col = np.broadcast_arrays(colour, col)                       # (T, J, 3, 4)
        self._quat_colour = torch.as_tensor(colour.reshape(-1))
        self._quat_col = torch.as_tensor(col.reshape(-1))
        # q entries: for each row, the frames w..w+W-1 of its window (ending at the anchor's next
        # frame), every step coordinate
        w = np.clip(anchor + 2 - WINDOW, 0, T - WINDOW)                     # window start of each row
        self._q_free = anchor < 0
        self._frames = frames = _colour_frames(w)                           # (m, W): frame of colour k
        self._frames_t = torch.as_tensor(frames)
        self._frame_mask = torch.as_tensor((np.arange(T)[None] % WINDOW == np.arange(WINDOW)[:, None]).astype(np.float64))
        self._poff, self._psize = poff, psize
        # the rows that touch parameters, as their own small CSR (the Gauss-Newton matrix's
        # parameter blocks and the parameter part of gradients); the full pattern only on demand
        self._param_rows = has = np.flatnonzero(psize > 0)
        self._p_row, self._p_colour, self._p_indices, self._p_indptr = self._csr_pattern(has)
        self._full = None
        self._build_gn_pattern(w)
        self._param_pairs()

    def _csr_pattern(self, rows: np.ndarray):
        """For the Jacobian rows ``rows`` (sorted): per stored entry, its row, its colour, its
        column, and the CSR row pointer (len(rows) + 1) of the submatrix."""
        nt, nqt = self.space.nt, self.space.nqt
        frames, poff, psize = self._frames[rows], self._poff[rows], self._psize[rows]
        k = np.arange(WINDOW)
        rank = np.repeat(np.arange(len(rows)), WINDOW * nt)
        cols_q = (frames[:, :, None] * nt + np.arange(nt)).reshape(-1)
        colour_q = np.tile((k[:, None] * nt + np.arange(nt)).reshape(-1), len(rows))
        has = np.flatnonzero(psize > 0)
        rank_p = np.repeat(has, psize[has])
        j = np.concatenate([np.arange(s) for s in psize[has]]) if len(has) else np.zeros(0, np.int64)
        cols_p = nqt + np.repeat(poff[has], psize[has]) + j
        rk = np.concatenate([rank, rank_p])
        cols = np.concatenate([cols_q, cols_p])
        colour = np.concatenate([colour_q, WINDOW * nt + j])
        order = np.lexsort((cols, rk))
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rk, minlength=len(rows)))])
        return rows[rk[order]], colour[order], cols[order], indptr


def _rows(problem: Problem, z: torch.Tensor, states: LevelStates | None = None, points=None,
          moments=None) -> torch.Tensor:
    """All rows of ``problem`` at z in the terms' own units, [c; g; r]."""
    T, n = problem.q_sketch.shape
    ev = evaluate(problem, z[:T * n].reshape(T, n), z[T * n:], states, points, moments)
    # one concatenation: under the Jacobian's vmap every cat copies all tangents (65 MB at 4x)
    parts = [*ev.equalities.values(), *ev.inequalities.values(), *ev.residuals.values()]
    return torch.cat(parts) if parts else z.new_zeros(0)


def _colour_frames(w: np.ndarray) -> np.ndarray:
    """(len(w), WINDOW): in the window of frames w..w+WINDOW-1, the frame whose index mod WINDOW is k."""
    return w[:, None] + (np.arange(WINDOW)[None] - w[:, None]) % WINDOW


class Linearization:
    """Residual values and the step-space Jacobian at one point, with the products a
    Gauss-Newton step needs: the coupled rows compressed (one column per colour), the separable
    terms as per-frame feature derivatives G_t (rows F_{t+1} - F_t or F_t)."""

    def __init__(self, res: Residuals, values: torch.Tensor, JV: torch.Tensor, separable=()):
        self.res, self.values, self.JV = res, values, JV
        # per group of separable blocks (Residuals._groups): (kind, row table (F, K) of rows of
        # [c; g; r], m for padding; G (T, n_t, K))
        self.separable = list(separable)
        self._J = self._Jp = None
        self._gn = None         # the last Gauss-Newton matrix's (weights, curvature, blocks, pattern)

    @property
    def J(self) -> sp.csr_matrix:
        """The Jacobian (m, N_t) in step coordinates, as CSR (= dr/dz P, :meth:`StepSpace.P`)."""
        if self._J is None:
            R = self.res
            if R._full is None:
                R._full = R._csr_pattern(np.arange(R.mc))
            row, colour, indices, indptr = R._full
            Jc = sp.csr_matrix((self.JV.numpy()[colour, row], indices, indptr), shape=(R.mc, R.space.Nt)).tocoo()
            parts = [(R._c_rows[Jc.row], Jc.col, Jc.data)] + [self._separable_coo(kind, table.numpy(), G)
                                                             for kind, table, G in self.separable]
            rows, cols, data = (np.concatenate(x) for x in zip(*parts))
            self._J = sp.csr_matrix((data, (rows, cols)), shape=(R.m, R.space.Nt))
        return self._J

    def _separable_coo(self, kind: str, table: np.ndarray, G: torch.Tensor):
        """(rows, columns, values) of a group's entries (its padding left out)."""
        T, nt, K = G.shape
        g = G.transpose(1, 2).numpy()                                        # (T, K, nt)
        frame_cols = np.arange(T)[:, None, None] * nt + np.arange(nt)        # (T, 1, nt)
        if kind == "unary":
            cols = np.broadcast_to(frame_cols, g.shape).reshape(T * K, nt)
            data = g.reshape(T * K, nt)
        else:                                    # row (t, k): -G_t[k] on frame t, G_{t+1}[k] on t + 1
            cols = np.concatenate([np.broadcast_to(frame_cols[:-1], (T - 1, K, nt)),
                                   np.broadcast_to(frame_cols[1:], (T - 1, K, nt))], axis=2).reshape(-1, 2 * nt)
            data = np.concatenate([-g[:-1], g[1:]], axis=2).reshape(-1, 2 * nt)
        rows = np.broadcast_to(table.reshape(-1, 1), cols.shape)
        keep = rows < self.res.m
        return rows[keep], cols[keep], data[keep]

    @property
    def J_params(self) -> sp.csr_matrix:
        """The coupled rows that touch parameters (``res._param_rows``, indices of coupled rows)."""
        if self._Jp is None:
            R = self.res
            data = self.JV.numpy()[R._p_colour, R._p_row]
            self._Jp = sp.csr_matrix((data, R._p_indices, R._p_indptr), shape=(len(R._param_rows), R.space.Nt))
        return self._Jp

    def rmatvec(self, v: np.ndarray) -> np.ndarray:
        """J^T v (N_t,), or J^T V (N_t, k) for the columns of V (m, k) at the cost of about one:
        the coupled rows straight from the compressed columns (row r's colour block k belongs to
        the frame ``_frames[r, k]``; the parameter part from the parameter rows), the separable
        ones from their G."""
        R = self.res
        T, nt = R.T, R.space.nt
        v = np.asarray(v, dtype=np.float64)
        V = v.reshape(len(v), -1)
        k = V.shape[1]
        Vc = V[R._c_rows]                                                   # (mc, k)
        M = (self.JV[:WINDOW * nt, :, None] * torch.as_tensor(Vc)).reshape(WINDOW, nt, R.mc, k)
        out = torch.zeros(T, nt, k, dtype=torch.float64)
        for w in range(WINDOW):
            out.index_add_(0, R._frames_t[:, w], M[w].permute(1, 0, 2))
        V_ext = torch.as_tensor(np.concatenate([V, np.zeros((1, k))]))      # the padding rows: 0
        for kind, table, G in self.separable:
            out += torch.einsum("tnr,trk->tnk", G, _on_frames(kind, V_ext[table], -1.0))
        g = np.concatenate([out.numpy().reshape(-1, k), np.zeros((R.space.n_params, k))])
        if len(R._param_rows):
            gp = self.J_params.T @ Vc[R._param_rows]
            g[R.space.nqt:] += gp[R.space.nqt:]
        return g.reshape(-1) if v.ndim == 1 else g

    def matvec(self, d: np.ndarray) -> np.ndarray:
        """J d (m,): the rows' first-order change along the step d (N_t,), the transpose of
        :meth:`rmatvec` (coupled rows from the compressed columns, separable ones from their G)."""
        R = self.res
        T, nt, nqt = R.T, R.space.nt, R.space.nqt
        d = np.asarray(d, dtype=np.float64)
        D = torch.as_tensor(d[:nqt]).reshape(T, nt)
        JV = self.JV[:WINDOW * nt].reshape(WINDOW, nt, R.mc)
        jc = sum((JV[w].T * D[R._frames_t[:, w]]).sum(1) for w in range(WINDOW)).numpy()
        if len(R._param_rows):
            dp = np.concatenate([np.zeros(nqt), d[nqt:]])
            jc[R._param_rows] += self.J_params @ dp
        out = np.zeros(R.m + 1)                                            # (the padding row: m)
        out[R._c_rows] = jc
        for kind, table, G in self.separable:
            v = torch.einsum("tnk,tn->tk", G, D)
            if kind == "pair":
                v = v[1:] - v[:-1]
            out[table.numpy().reshape(-1)] = v.numpy().reshape(-1)
        return out[:R.m]

    def _add_separable(self, blocks: torch.Tensor, weights: np.ndarray) -> None:
        """Adds the separable terms' frame blocks, weighted by ``weights`` (rows of [c; g; r]),
        into ``blocks`` (T, 2 WINDOW - 1, n_t, n_t): G_t^T W G_t on the diagonal and, for pair
        terms, -G_t^T W G_{t+1} beside it."""
        T, c = self.res.T, WINDOW - 1                                  # c: the diagonal blocks
        w_ext = np.append(weights, 0.0)                               # the padding rows: 0
        for kind, table, F in self.separable:
            w = w_ext[table.numpy()]
            if not w.any():
                continue
            # the objectives weigh every row of a frame alike (1, or 0 in the projection): then
            # the weights scale the products instead of the (T, n_t, K) factors (2 of 8 ms)
            uniform = bool((w == w[:, :1]).all())
            w = torch.as_tensor(w[:, :1] if uniform else w)
            wd = _on_frames(kind, w, 1.0)                             # (T, K or 1) weights of G_t^T G_t
            for a in range(0, T, FRAME_CHUNK):                        # in chunks of frames (cache)
                b = min(a + FRAME_CHUNK, T)
                if uniform:
                    blocks[a:b, c] += (F[a:b] @ F[a:b].transpose(1, 2)) * wd[a:b, :, None]
                else:
                    blocks[a:b, c] += (F[a:b] * wd[a:b, None, :]) @ F[a:b].transpose(1, 2)
                if kind == "pair":                                    # rows frame t, columns t + 1
                    e = min(b, T - 1)
                    if uniform:
                        U = (F[a:e] @ F[a + 1:e + 1].transpose(1, 2)) * (-w[a:e, :, None])
                    else:
                        U = (F[a:e] * (-w[a:e, None, :])) @ F[a + 1:e + 1].transpose(1, 2)
                    blocks[a:e, c + 1] += U
                    blocks[a + 1:e + 1, c - 1] += U.transpose(1, 2)

    def gauss_newton(self, weights: np.ndarray, curvature: torch.Tensor | None = None) -> sp.csc_matrix:
        """J^T diag(weights) J (N_t, N_t) on the fixed pattern of :meth:`Residuals._h_pattern`:
        the coupled q-q part from dense window blocks (batched products, in chunks) plus the separable
        terms' frame blocks (G_t^T W G_t and, for pair terms, -G_t^T W G_{t+1}), the parameter
        parts from outer products of the few rows that touch parameters; plus ``curvature``
        (T, n_t, n_t) on the frames' diagonal blocks (:meth:`Residuals.curvature`). Where the
        weights differ from the previous call's on separable rows only (the solver's model with a
        few more inequality rows active), the previous matrix is updated by those rows' blocks."""
        R = self.res
        T, n = R.T, R.space.nt
        weights = np.asarray(weights, dtype=np.float64)
        if self._gn is not None:
            updated = self._gauss_newton_update(weights, curvature)
            if updated is not None:
                return updated
        wc = weights[R._c_rows]
        sw = torch.as_tensor(np.sqrt(wc))
        # rows (mc + 1, 3n), then each window's rows gathered as contiguous rows (gathering
        # columns of the (3n, mc) layout instead was the slowest part of the assembly)
        A = torch.cat([self.JV[:WINDOW * n].T * sw[:, None], torch.zeros(1, WINDOW * n, dtype=torch.float64)])
        # the q-q blocks, then the parameter-q and parameter blocks, in one flat buffer: the
        # pattern's ``take`` gathers from it directly
        npairs, nblocks, pmax = R._h_sizes if R.space.n_params else (0, 0, 0)
        sizes = [T * (2 * WINDOW - 1) * n * n, npairs * pmax * n, nblocks * pmax * pmax]
        flat = torch.zeros(sum(sizes), dtype=torch.float64)
        store = flat[:sizes[0]].view(T * (2 * WINDOW - 1), n * n)
        # slots (windows) in chunks, so that the products stay in cache (16x: 0.41 s a call at once)
        for s0 in range(0, len(R._pad), FRAME_CHUNK):
            Ac = A[R._pad[s0:s0 + FRAME_CHUNK]]                      # (slots, width, 3n)
            G = (Ac.transpose(1, 2) @ Ac).reshape(-1, WINDOW, n, WINDOW, n).permute(0, 1, 3, 2, 4).reshape(-1, n * n)
            store.index_add_(0, R._blk[WINDOW ** 2 * s0:WINDOW ** 2 * (s0 + FRAME_CHUNK)], G)
        blocks = store.view(T, 2 * WINDOW - 1, n, n)                  # (frame, frame offset + W - 1)
        c = WINDOW - 1                                                # the diagonal blocks
        self._add_separable(blocks, weights)
        if curvature is not None:
            blocks[:, c] += curvature
        if R.space.n_params:
            P = torch.as_tensor(R._param_rows)
            Jp = self.JV[WINDOW * n:WINDOW * n + pmax, P].T                # (|P|, pmax)
            WJp = Jp * torch.as_tensor(wc[R._param_rows])[:, None]
            flat[sizes[0] + sizes[1]:].view(nblocks, pmax, pmax).index_add_(
                0, R._pp_block, WJp[:, :, None] * Jp[:, None, :])
            Q = torch.as_tensor(R._pq_rows)
            Jq = self.JV[:WINDOW * n, P[Q]].T.reshape(-1, WINDOW, n)       # (|Q|, frame k, n)
            flat[sizes[0]:sizes[0] + sizes[1]].view(npairs, pmax, n).index_add_(
                0, R._pq_pair, (WJp[Q][:, None, :, None] * Jq[:, :, None, :]).reshape(-1, pmax, n))
            # which (parameter, frame) rows of H can be nonzero, from the unweighted products:
            # a parameter enters its rows linearly with constant coefficients (the curves are
            # linear in their knots), so Jp's pattern is fixed, and a row either depends on a
            # window frame or not; grown (a new analysis) should a later point show more
            coupled = torch.zeros(npairs, pmax, dtype=torch.float64).index_add_(
                0, R._pq_pair, (Jp[Q].abs()[:, None, :] * (Jq.abs().sum(-1) > 0)[:, :, None]).reshape(-1, pmax))
            live = coupled.numpy() > 0
            if R._pq_live is not None:
                live |= R._pq_live
            indices, indptr, take = R._h_pattern(live)
        else:
            indices, indptr, take = R._h_pattern(np.zeros((0, 0), bool))
        self._gn = (weights.copy(), curvature, flat, (indices, indptr, take))
        data = flat.numpy()[take]
        return sp.csc_matrix((data, indices, indptr), shape=(R.space.Nt, R.space.Nt))

    def _gauss_newton_update(self, weights: np.ndarray, curvature) -> sp.csc_matrix | None:
        """The previous :meth:`gauss_newton` matrix with the weights of separable rows changed to
        ``weights`` (and ``curvature`` for the previous one), or None when coupled rows changed
        (whose products are not kept)."""
        R = self.res
        w0, curv0, flat0, (indices, indptr, take) = self._gn
        dw = weights - w0
        if dw[R._c_rows].any():
            return None
        T, n = R.T, R.space.nt
        flat = flat0.clone()
        blocks = flat[:T * (2 * WINDOW - 1) * n * n].view(T, 2 * WINDOW - 1, n, n)
        self._add_separable(blocks, dw)
        for k, sign in ((curvature, 1.0), (curv0, -1.0)):
            if k is not None:
                blocks[:, WINDOW - 1] += sign * k
        self._gn = (weights.copy(), curvature, flat, (indices, indptr, take))
        return sp.csc_matrix((flat.numpy()[take], indices, indptr), shape=(R.space.Nt, R.space.Nt))


def _on_frames(kind: str, u: torch.Tensor, sign: float) -> torch.Tensor:
    """Per-row values u (F, K, ...) of a separable group gathered onto the frames (T, K, ...): a
    pair row (t, t+1) goes to frame t + 1 and, times ``sign``, to frame t (-1 for J^T v, +1 for
    the weights of the diagonal blocks); a unary row stays on its frame."""
    if kind == "unary":
        return u
    out = u.new_zeros(u.shape[0] + 1, *u.shape[1:])
    out[1:] += u
    out[:-1] += sign * u
    return out
