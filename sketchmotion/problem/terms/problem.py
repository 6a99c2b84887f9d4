"""The spacetime problem as data (paper, sections 6-8): its unknowns and its lists of terms.

A :class:`Problem` lists its unknowns (the poses ``q[T, n]`` and per-stage momentum parameters)
and its terms, each plain data with the frames it touches (the kinds: :mod:`sketchmotion.problem.terms`).
Nothing here knows about a solver.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .base import kind_of


@dataclass
class Problem:
    """Unknowns: ``q`` (T, n) and the parameter vector laid out by ``params`` (name -> (offset,
    size)). ``q_sketch`` is the interpolated sketch, ``lower``/``upper`` the DOF bounds. Terms:
    ``equalities`` (rows == 0), ``inequalities`` (rows >= 0), ``objectives`` (weighted sums of
    squares; a constraint kind listed here is soft)."""
    character: object
    fps: float
    q_sketch: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    params: dict = field(default_factory=dict)
    equalities: list = field(default_factory=list)
    inequalities: list = field(default_factory=list)
    objectives: list = field(default_factory=list)
    stages: list = field(default_factory=list)
    initial_params: np.ndarray | None = None      # parameters fitted to the sketch (the builder's)

    @property
    def n_frames(self) -> int:
        return self.q_sketch.shape[0]

    @property
    def n_params(self) -> int:
        return sum(size for _, size in self.params.values())

    @property
    def n_variables(self) -> int:
        return self.q_sketch.size + self.n_params

    def start_point(self, q0=None, params0=None) -> tuple[np.ndarray, np.ndarray]:
        """A solver's start: q0 (default: the sketch) and params0 (default: ``initial_params``,
        else zeros), checked against the problem's shapes."""
        q = np.array(self.q_sketch if q0 is None else q0, dtype=np.float64)
        default = self.initial_params if self.initial_params is not None else np.zeros(self.n_params)
        p = np.array(default if params0 is None else params0, dtype=np.float64)
        if q.shape != self.q_sketch.shape or p.shape != (self.n_params,):
            raise ValueError(f"a start needs q {self.q_sketch.shape} and params ({self.n_params},), "
                             f"got {q.shape} and {p.shape}")
        return q, p

    def add_param(self, name: str, size: int) -> str:
        if name in self.params:
            raise ValueError(f"parameter {name!r} defined twice")
        self.params[name] = (self.n_params, size)
        return name

    def check(self) -> None:
        """NotImplementedError for a term of no registered kind; ValueError for a constraint
        listed against its sense (an inequality kind among the equalities or the reverse, an
        objective kind among the constraints) or an objective without a weight."""
        for role, terms in (("equality", self.equalities), ("inequality", self.inequalities)):
            for t in terms:
                if kind_of(t).sense != role:
                    raise ValueError(f"term {t.name!r} ({type(t).__name__}) is an {kind_of(t).sense}, "
                                     f"listed among the {role} terms")
        for t in self.objectives:
            kind_of(t)
            if not hasattr(t, "weight"):
                raise ValueError(f"term {t.name!r} ({type(t).__name__}) has no weight: it cannot be an objective")

    def sizes(self, terms) -> dict[str, int]:
        """Rows per term name (from each term's layout)."""
        return {t.name: len(kind_of(t).layout(t, self)[0]) for t in terms}

    def units(self, terms) -> np.ndarray:
        """Per row of ``terms`` (in order), its unit: what makes residuals comparable for a
        solver (metres and radians are 1; momentum terms carry their ``scale``, a curve's shape
        conditions its unit and square)."""
        out = [np.broadcast_to(np.asarray(t.units(), dtype=np.float64), (n,)) for t, n in zip(terms, self.sizes(terms).values())]
        return np.concatenate(out) if out else np.zeros(0)

    def summary(self) -> dict:
        count = lambda terms: {type(t).__name__: sum(type(u) is type(t) for u in terms) for t in terms}  # noqa
        return {"frames": self.n_frames, "dofs": self.q_sketch.shape[1], "variables": self.n_variables,
                "parameters": self.n_params, "equalities": count(self.equalities),
                "inequalities": count(self.inequalities),
                "objectives": [getattr(o, "kind", "") or f"soft {type(o).__name__}" for o in self.objectives],
                "stages": [(k, a, b) for k, a, b in self.stages]}
