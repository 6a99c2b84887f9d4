"""Evaluate a :class:`~sketchmotion.problem.terms.Problem` with torch (float64, differentiable):
one forward-kinematics pass, then each term kind's rows over all its terms at once."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..kinematics import (LevelStates, Moments, interval_momentum, mass_moments, mass_points, tables,
                          world_states_by_level)
from ..kinematics.dual import constant
from .terms import Problem, kind_of
from .terms.base import f64, group_constants


@dataclass
class Evaluation:
    """Residuals of every equality (== 0), values of every inequality (>= 0), and every
    objective term as a residual vector (``residuals``) whose squares sum to its value."""
    equalities: dict
    inequalities: dict
    residuals: dict

    @property
    def objectives(self) -> dict:
        return {k: (r * r).sum() for k, r in self.residuals.items()}

    @property
    def objective(self) -> torch.Tensor:
        return sum(self.objectives.values(), torch.zeros((), dtype=torch.float64))

    def max_violation(self) -> dict[str, float]:
        """Largest ``|residual|`` per equality kind and largest shortfall per inequality kind."""
        out: dict[str, float] = {}
        for terms, f in ((self.equalities, lambda r: r.abs()), (self.inequalities, lambda g: (-g).clamp(min=0))):
            for name, r in terms.items():
                kind = name.split(":")[0]
                v = float(f(r).max()) if r.numel() else 0.0
                out[kind] = max(out.get(kind, 0.0), v)
        return out


class TorchContext:
    """What the term kinds' torch rows read: the problem, the poses ``q`` (T, n) and
    ``params``, the bodies' transforms ``X`` (3, 4, B', T, level order; body b at ``pos[b]``),
    the COM ``com`` (T, 3) and the interval momenta ``mom``, and on demand the bodies' rotations
    (:meth:`rotations`) and mass points (:meth:`points`)."""

    def __init__(self, problem: Problem, q, params, states: LevelStates | None, points, moments: Moments | None):
        ch = self.character = problem.character
        self.problem, self.fps, self.q, self.params = problem, problem.fps, q, params
        self.total_mass = ch.total_mass
        st = self._states = world_states_by_level(ch, q) if states is None else states
        self.X, self.pos = st.X, (tables(ch).perm if st.perm is None else st.perm)
        self._points = points
        if moments is None:
            moments = mass_moments(ch, self.points())
        self._moments = moments
        self.com, self.mom = moments.C.T, interval_momentum(ch, moments, problem.fps)   # (T, 3); (T - 1, 3)
        self.key = (problem.fps, tuple(problem.params.items()))         # what grouped constants depend on

    @property
    def q_sketch(self) -> torch.Tensor:
        return torch.as_tensor(self.problem.q_sketch, dtype=self.q.dtype)

    def param(self, name: str) -> torch.Tensor:
        off, size = self.problem.params[name]
        return self.params[off:off + size]

    def points(self) -> torch.Tensor:
        """Every body's mass points (3, 4, B, T)."""
        if self._points is None:
            if self._states.perm is not None:
                raise ValueError("mass points need every body's transform, the states hold some bodies only")
            self._points = mass_points(self.character, self.X)
        return self._points

    def rotations(self):
        """``at(frames)``: the bodies' world rotations (3, 3, B, F) at ``frames``, level order."""
        m = self._moments
        if m.R is not None:
            R, held = m.R, m.R_frames
        elif self._states.perm is not None:
            raise ValueError("terms that read how bodies turn need every body's rotation, the states hold some only")
        else:
            R, held = self.X[:, :3], None
        return lambda frames: R[..., frames if held is None else torch.searchsorted(held, frames)]


def _by_kind(terms: list) -> list[tuple[type, tuple]]:
    """The terms grouped by kind, kinds in order of first appearance."""
    groups: dict[type, list] = {}
    for t in terms:
        groups.setdefault(kind_of(t), []).append(t)
    return [(cls, tuple(ts)) for cls, ts in groups.items()]


def evaluate(problem: Problem, q: torch.Tensor, params: torch.Tensor, states: LevelStates | None = None,
             points: torch.Tensor | None = None, moments: Moments | None = None) -> Evaluation:
    """All terms of ``problem`` at poses q (T, n) and parameters (n_params,); ``states`` are the
    bodies' world transforms at q (:func:`world_states_by_level`), ``points`` their mass
    points (:func:`mass_points`) and ``moments`` the points' :func:`mass_moments`, when the
    caller has them (the solver differentiates these per-frame quantities separately)."""
    ctx = TorchContext(problem, q, params, states, points, moments)
    out = []
    for role, terms in (("hard", problem.equalities), ("hard", problem.inequalities), ("soft", problem.objectives)):
        rows = {}
        for cls, ts in _by_kind(terms):
            got = cls.torch_rows(ts, ctx)
            if role == "soft":
                got = _weighted(problem, cls, ts, got, q)
            rows.update(zip((id(t) for t in ts), got))
        out.append({t.name: rows[id(t)] for t in terms})
    return Evaluation(*out)


def _weighted(problem: Problem, cls, terms: tuple, rows: list, like: torch.Tensor) -> list:
    """Soft rows: sqrt(weight) times the rows over their units, an inequality's shortfalls only."""
    def make(ts):
        sizes = list(problem.sizes(ts).values())
        w = np.concatenate([np.full(n, np.sqrt(t.weight)) for t, n in zip(ts, sizes)])
        return f64(w / problem.units(ts)), sizes
    factor, sizes = group_constants(terms, make, ("soft", problem.fps))
    r = rows[0] if len(rows) == 1 else torch.cat(rows)
    r = constant(factor, like) * r
    if cls.sense == "inequality":
        r = torch.clamp(r, max=0.0)
    return [r] if len(rows) == 1 else list(torch.split(r, sizes))


def term_sizes(problem: Problem) -> tuple[dict, dict, dict]:
    """Rows per term name: equalities, inequalities, objective residuals (from the layouts)."""
    problem.check()
    return problem.sizes(problem.equalities), problem.sizes(problem.inequalities), problem.sizes(problem.objectives)
