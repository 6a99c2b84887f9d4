"""What every term kind is: its rows' sense, layout and units, and the evaluators' hooks.

A kind is a frozen dataclass deriving from :class:`Term` and decorated with :func:`register`.
Its module holds everything about it: the data, its torch rows (:meth:`Term.torch_rows`, batched
over the kind's terms), its CasADi rows (:meth:`Term.casadi`), its row layout for the solver's
sparsity pattern (:meth:`Term.layout`) and, for rows of one frame's pose only
(:attr:`Term.separable`), their per-frame derivative (:meth:`Term.frame_jacobian`). The
evaluators (:mod:`..torch_eval`, :mod:`..casadi_eval`) and the solver's residual assembly
(:mod:`sketchmotion.solve.residuals`) loop over the kinds; ``tests/test_terms.py`` checks every
registered kind.

The same kind may be listed among a problem's equalities or inequalities (hard, by its
:attr:`~Term.sense`) or among its objectives (soft: ``weight`` times the squares of its rows,
an inequality's shortfalls only, each divided by its unit).
"""
from __future__ import annotations

from typing import ClassVar

import numpy as np
import torch

KINDS: dict[str, type] = {}


def register(cls: type) -> type:
    """Adds the term kind ``cls`` to :data:`KINDS` (by class name); a class decorator."""
    if cls.__name__ in KINDS and KINDS[cls.__name__] is not cls:
        raise ValueError(f"two term kinds are named {cls.__name__}")
    if cls.sense not in ("equality", "inequality", "objective"):
        raise ValueError(f"{cls.__name__}.sense must be 'equality', 'inequality' or 'objective', got {cls.sense!r}")
    KINDS[cls.__name__] = cls
    return cls


def kind_of(term) -> type:
    """The registered kind of ``term``, or NotImplementedError naming what is not known."""
    cls = type(term)
    if KINDS.get(cls.__name__) is not cls:
        what = getattr(term, "kind", None) or cls.__name__
        raise NotImplementedError(f"no term kind {what!r} is registered (known: {', '.join(sorted(KINDS))})")
    return cls


class Term:
    """The base of the term kinds (not itself a kind). Subclasses are frozen dataclasses whose
    first field is ``name``; its part before ':' names the kind in reports."""

    #: what the rows mean: 'equality' (== 0), 'inequality' (>= 0) or 'objective' (residuals whose
    #: squares, times ``weight``, add to the objective)
    sense: ClassVar[str] = "equality"
    #: 'unary' when every row reads one frame's pose only (the frame of its anchor), 'pair' when
    #: it reads frames t and t + 1 only (anchor t) as a difference of per-frame features; None
    #: otherwise. Separable rows get their Jacobian from :meth:`frame_jacobian`, not from the
    #: solver's coloured products.
    separable: ClassVar[str | None] = None
    #: whether the solver's own products cannot differentiate the rows (they read every body's
    #: rotation on three frames): the kind then gives :meth:`coupled_jacobian`
    own_jacobian: ClassVar[bool] = False

    name: str

    @classmethod
    def example(cls, problem, rng: np.random.Generator) -> "Term":
        """A small instance on ``problem`` (a few frames; it adds the parameters it reads), for
        the checks that every kind passes (``tests/test_terms.py``)."""
        raise NotImplementedError(f"{cls.__name__} gives no example: add one to join tests/test_terms.py")

    # -- layout ------------------------------------------------------------------------------
    def layout(self, problem) -> tuple[np.ndarray, tuple[str, ...]]:
        """(anchor frame of each row, the parameter blocks the rows read). A row anchored at
        frame a reads the poses of frames a - 1 .. a + 1 at most (an interval a..a+1 is anchored
        at a); -1: it reads parameters only. Its length is the term's number of rows."""
        raise NotImplementedError(f"{type(self).__name__} gives no row layout")

    def units(self) -> np.ndarray | float:
        """Each row's unit (broadcast over the rows): hard rows are divided by it for the
        solvers, soft ones before squaring. Momentum terms carry their ``scale``."""
        return getattr(self, "scale", 1.0)

    def turn_frames(self) -> np.ndarray | None:
        """The frames whose body rotations the rows read directly (not through the mass
        points' moments), or None."""
        return None

    # -- torch ---------------------------------------------------------------------------------
    @classmethod
    def torch_rows(cls, terms: tuple, ctx) -> list[torch.Tensor]:
        """The rows of each of ``terms`` (all of this kind, in order) at the torch context
        ``ctx`` (:class:`~sketchmotion.problem.torch_eval.TorchContext`); kinds that come many to
        a problem batch them (under the solver's vmapped forward mode each torch op costs about
        as much as a whole batch)."""
        return [t.torch(ctx) for t in terms]

    def torch(self, ctx) -> torch.Tensor:
        raise NotImplementedError(f"the torch evaluator does not know the term {type(self).__name__}")

    # -- CasADi --------------------------------------------------------------------------------
    def casadi(self, ctx):
        """The rows as a CasADi column at ``ctx`` (:class:`~sketchmotion.problem.casadi_eval.CasadiContext`),
        in the torch rows' order."""
        raise NotImplementedError(f"the CasADi backend does not support the term {type(self).__name__}")

    def casadi_value(self, ctx):
        """An objective kind's unweighted value (its rows' sum of squares)."""
        import casadi as ca
        return ca.sumsqr(self.casadi(ctx))

    # -- per-frame derivatives (separable kinds) ---------------------------------------------
    @classmethod
    def frame_table(cls, terms: tuple, where: dict, T: int, sentinel: int):
        """(table, rows, aux): the rows of [c; g; r] that each frame holds, (F, K) with F = T
        (unary) or T - 1 (pair), ``sentinel`` for padding; the same rows in the order in which
        :meth:`frame_jacobian` takes their scales; and whatever it needs besides. ``where``
        maps id(term) -> its rows."""
        F = T if cls.separable == "unary" else T - 1
        table = np.concatenate([where[id(t)].reshape(F, -1) for t in terms], axis=1)
        return table, table.reshape(-1), None

    @classmethod
    def frame_jacobian(cls, terms: tuple, aux, lin, scale: np.ndarray, out: torch.Tensor) -> None:
        """Writes into ``out`` (T, n_t, K) the derivatives of the table's rows (unary: on each
        frame; pair: of the per-frame features whose differences they are) along each step
        coordinate of that frame, times ``scale`` (the rows' solver scale, in their order) and the
        weight (objectives). ``lin``: :class:`~sketchmotion.solve.tangents.FrameTangents`."""
        raise NotImplementedError(f"{cls.__name__} gives no per-frame derivative")


# -- constants made once per term -----------------------------------------------------------
# A term's constant tensors (indices, values, times), made once per term object: a solve
# evaluates the same problem hundreds of times. Terms are frozen, so a term object's constants
# never change given the context (frame rate, parameter layout), which is checked; keyed by id
# with the term kept, so an id cannot be reused while its entry lives.
_CONSTANTS: dict[int, tuple] = {}
_GROUPS: dict[tuple, tuple] = {}


def constants(key, make, context=None):
    """``make()`` for the object ``key`` in ``context``, made once."""
    hit = _CONSTANTS.get(id(key))
    if hit is None or hit[0] is not key or hit[1] != context:
        if len(_CONSTANTS) > 20000:                 # a long notebook session: start again
            _CONSTANTS.clear()
        hit = _CONSTANTS[id(key)] = (key, context, make())
    return hit[2]


def group_constants(terms: tuple, make, context=None):
    """``make(terms)`` for terms evaluated together, kept with the first term (the same terms
    in the same order checked; ``context``, hashable, is part of the key)."""
    key = (id(terms[0]), context)
    hit = _GROUPS.get(key)
    if hit is None or hit[0] != terms:
        if len(_GROUPS) > 20000:
            _GROUPS.clear()
        hit = _GROUPS[key] = (terms, make(terms))
    return hit[1]


def long(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, dtype=np.int64))


def f64(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, dtype=np.float64))


def repeat(frames, per_frame: int) -> np.ndarray:
    """Anchors: each of ``frames`` ``per_frame`` times (the rows of one frame together)."""
    return np.repeat(np.asarray(frames, dtype=np.int64), per_frame)


def split(rows: torch.Tensor, sizes: list[int]) -> list[torch.Tensor]:
    return [rows] if len(sizes) == 1 else list(torch.split(rows, sizes))
