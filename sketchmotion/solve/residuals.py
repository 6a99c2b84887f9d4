"""The problem as one vector function of z = [q.flatten(), params] with an exact sparse Jacobian
in the solver's step space (:mod:`.step_space`).

The rows split two ways. The separable ones (those of kinds with
:attr:`~sketchmotion.problem.terms.Term.separable`: contacts, ground clearances, quaternion
norms, ball limits, mass displacement, DOF velocity, closeness to the sketch; 97% of the rows)
read one frame's pose, or two neighbours' features: their derivatives follow from each frame's
own tangents (:mod:`.tangents`), which come first, from the joint axes. The coupled ones (the
momentum terms, keyframes, curve parameters) read neighbouring frames through the mass points'
moments: forward-mode products (``torch.func.jvp`` under ``vmap``) along one seed per colour of
the pattern (:mod:`.pattern`) recover them exactly, whatever the number of frames, so the cost
grows linearly with the motion's length. Kinds that these products cannot push through the
moments (:attr:`~sketchmotion.problem.terms.Term.own_jacobian`) give their own. The products'
seeds are the tangent directions themselves, so they give the Jacobian in step coordinates
directly.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from ..kinematics import LevelStates, Moments, mass_moments, mass_points, moment_tangents, world_states_by_level
from ..kinematics.dual import is_transformed
from ..problem import Problem, evaluate, term_sizes
from ..problem.terms import kind_of
from .linearization import Linearization
from .pattern import WINDOW, SparsityPattern
from .step_space import StepSpace
from .tangents import StepAxes


class Residuals(SparsityPattern):
    """z -> (c, g, r): scaled equalities (== 0), scaled inequalities (>= 0), objective residuals
    (objective = ``|r|^2``), for ``problem``; :meth:`jacobian` linearizes all three in step space."""

    def __init__(self, problem: Problem):
        self.problem = pb = problem
        self.T, self.n = pb.q_sketch.shape
        if self.T < 3:
            raise ValueError(f"a spacetime problem needs at least 3 frames, got {self.T}")
        self.nq = self.T * self.n
        self.N = self.nq + pb.n_params
        self.space = StepSpace(pb)
        self.eq_sizes, self.ineq_sizes, self.obj_sizes = term_sizes(pb)
        self.eq_scale = torch.as_tensor(pb.units(pb.equalities))
        self.ineq_scale = torch.as_tensor(pb.units(pb.inequalities))
        self.me, self.mi = int(sum(self.eq_sizes.values())), int(sum(self.ineq_sizes.values()))
        self.mo = int(sum(self.obj_sizes.values()))
        self.m = self.me + self.mi + self.mo
        self.row_scale = torch.cat([1.0 / self.eq_scale.reshape(-1), 1.0 / self.ineq_scale.reshape(-1),
                                    torch.ones(self.mo, dtype=torch.float64)])
        self._split_separable()
        self._split_own()
        # the frames whose rotations the coupled rows read directly (None: no such term)
        held = [t.turn_frames() for t in [*self._pushed.equalities, *self._pushed.inequalities,
                                          *self._pushed.objectives]]
        held = [h for h in held if h is not None]
        self._rotations = torch.as_tensor(np.unique(np.concatenate(held)), dtype=torch.long) if held else None
        self.axes = StepAxes(pb.character, self.space)
        self._build_pattern()
        # the last few points evaluated (z, transforms, mass points, unscaled rows): the solver
        # linearizes at the trial it accepts, whose forward kinematics and separable rows are then
        # known
        self._recent: list[tuple] = []

    def _split_own(self):
        """The coupled rows whose Jacobian the forward-mode products push through the mass
        points' moments (``_pushed``), apart from those of kinds with their own
        (``_own``: per term, its rows' positions among the coupled rows)."""
        c = self._coupled
        sizes = {**self.eq_sizes, **self.ineq_sizes, **self.obj_sizes}
        self._own, start, pushed_pos = [], 0, []
        for t in [*c.equalities, *c.inequalities, *c.objectives]:
            rows = np.arange(start, start + sizes[t.name])
            if kind_of(t).own_jacobian:
                self._own.append((t, rows))
            else:
                pushed_pos.append(rows)
            start += sizes[t.name]
        self._pushed_at = np.concatenate(pushed_pos) if pushed_pos else np.zeros(0, np.int64)
        own = {id(t) for t, _ in self._own}
        self._pushed = replace(c, **{role: [t for t in getattr(c, role) if id(t) not in own]
                                     for role in ("equalities", "inequalities", "objectives")})

    def _split_separable(self):
        """The separable terms apart from the rest ('coupled'): two sub-problems, the coupled
        rows' positions in [c; g; r] (``_c_rows``, ``_s_rows`` those of the separate
        sub-problem's [c; g; r]), and the separable kinds' frame tables in three groups, each
        linearized as one batch of per-frame products: constraints on single frames, objectives
        on single frames, objectives on pairs of frames (``_groups``: (kind, [(term kind, its
        terms, the rows its jacobian's scales follow, aux, its width in the table)], row table
        (F, K), the same as a tensor); ``m`` pads the table where a frame holds fewer rows)."""
        pb = self.problem
        separate = lambda ts: [t for t in ts if kind_of(t).separable]  # noqa: E731
        sep_e, sep_i, sep_o = separate(pb.equalities), separate(pb.inequalities), separate(pb.objectives)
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
        self._curved = []                 # (term, its rows) of the kinds with a curvature
        groups = {("unary", False): [], ("unary", True): [], ("pair", True): []}
        for objective, terms in ((False, sep_e + sep_i), (True, sep_o)):
            by_kind: dict = {}
            for t in terms:
                by_kind.setdefault(kind_of(t), []).append(t)
            for cls, ts in by_kind.items():
                table, rows, aux = cls.frame_table(tuple(ts), where, self.T, self.m)
                key = (cls.separable, objective)
                if key not in groups:
                    raise NotImplementedError(f"{cls.__name__}: separable constraints read one frame each")
                groups[key].append((cls, tuple(ts), rows, aux, table))
                self._curved += [(t, where[id(t)]) for t in ts if hasattr(t, "curvature")]
        self._groups = []
        for (kind, _), g in groups.items():
            if g:
                table = np.concatenate([tb for *_, tb in g], axis=1)
                self._groups.append((kind, [(c, ts, r, aux, tb.shape[1]) for c, ts, r, aux, tb in g], table,
                                     torch.as_tensor(table)))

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
        acceleration): one forward-kinematics pass for both."""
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
        tan = self.axes.at(q, *(known[:2] if known else (None, None)), dirs=dirs)
        X, Y = tan.X, tan.Y
        # the moments of the mass points along step coordinate k of each frame's own pose, split
        # by the frame that moves (pairs: two): each moving (coordinate, body) pair's share, summed
        pk = tan.moved[0]
        dM = [X.new_zeros(nt, *d.shape[:1], d.shape[2]).index_add_(0, pk, d.transpose(0, 1))
              for d in moment_tangents(ch, Y, tan.dYp, tan.moved[1])]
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
            primal += (X[:, :3][..., held],)
            vM += (by_colour((tan.rotation_tangents(held), held.numpy())),)
        # the coupled terms read the mass points' moments (and rotations) and z only (the
        # transforms' rows are separable)
        none = LevelStates(X[:, :, :0], perm=torch.full((ch.n_bodies,), -1, dtype=torch.long))
        f = lambda zz, MM: _rows(self._pushed, zz, none, moments=Moments(*MM, R_frames=held))  # noqa: E731

        def push(vz, vM):
            return torch.func.jvp(f, (z, primal), (vz, vM))

        vals_c, JV = torch.func.vmap(push, out_dims=(None, 0))(seeds, vM)
        if self._own:
            vals_p, JV_p = vals_c, JV
            vals_c, JV = vals_p.new_empty(self.mc), JV_p.new_empty(self.n_colours, self.mc)
            vals_c[self._pushed_at], JV[:, self._pushed_at] = vals_p, JV_p
            for t, at in self._own:
                vals_c[at], JV[:, at] = t.coupled_jacobian(self.problem, tan, self.n_colours, WINDOW)
        values = torch.empty(self.m, dtype=torch.float64)
        values[self._c_rows] = vals_c
        values[self._s_rows] = known[2][self._s_rows] if known else _rows(self._separate, z, LevelStates(X), Y)
        scale = self.row_scale.numpy()
        groups = []
        for kind, blocks, _, table in self._groups:       # each kind's G written into its group's
            G, at = X.new_empty(T, nt, table.shape[1]), 0
            for cls, terms, rows, aux, width in blocks:
                cls.frame_jacobian(terms, aux, tan, scale[rows], G[:, :, at:at + width])
                at += width
            groups.append((kind, table, G))
        return Linearization(self, values * self.row_scale, JV * self.row_scale[self._c_rows], groups)

    def curvature(self, z: np.ndarray, coef: np.ndarray) -> torch.Tensor | None:
        """Second-order part of a Gauss-Newton model that the Jacobian misses where it matters:
        for the terms whose kind gives one (the ball limits'), the rows' Hessians summed with
        ``coef`` (per row of [c; g; r]: weight times residual, negative on the active ones), as
        diagonal frame blocks (T, n_t, n_t); None without such terms or active rows."""
        out = None
        q = z[:self.nq].reshape(self.T, self.n)
        scale = self.row_scale.numpy()
        for t, rows in self._curved:
            c = (np.asarray(coef)[rows] * scale[rows]).reshape(self.T, -1)
            blk = t.curvature(self.problem, q, c, len(self.space.lin), self.space.nt)
            if blk is not None:
                out = blk if out is None else out + blk
        return None if out is None else torch.as_tensor(out)


def _rows(problem: Problem, z: torch.Tensor, states: LevelStates | None = None, points=None,
          moments=None) -> torch.Tensor:
    """All rows of ``problem`` at z in the terms' own units, [c; g; r]."""
    T, n = problem.q_sketch.shape
    ev = evaluate(problem, z[:T * n].reshape(T, n), z[T * n:], states, points, moments)
    # one concatenation: under the Jacobian's vmap every cat copies all tangents (65 MB at 4x)
    parts = [*ev.equalities.values(), *ev.inequalities.values(), *ev.residuals.values()]
    return torch.cat(parts) if parts else z.new_zeros(0)


