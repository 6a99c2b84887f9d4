"""Evaluate a :class:`~sketchmotion.problem.terms.Problem` with torch (float64, differentiable)."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from ..kinematics import (LevelStates, Moments, displacement_residuals, interval_momentum, mass_moments,
                          mass_points, tables, world_states_by_level)
from ..kinematics.dual import constant
from ..kinematics.fk import homogeneous
from ..kinematics.rotations import matmul_cm
from .terms import (COS_FLOOR, GRAVITY, SERIES_BELOW, BallLimit, CenterOfPressure, ContactPoint, CurveEnd, CurveShape,
                    FlightAngularMomentum, FlightCOM, FlightMomentum, FlightSpin,
                    GroundClearance,
                    GroundMomentum, Keyframe, Problem, QuaternionNorm, SegmentRotation, curve_basis, pressure_rows,
                    theta_over_sin_series)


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
        """Largest |residual| per equality kind and largest shortfall per inequality kind."""
        out: dict[str, float] = {}
        for terms, f in ((self.equalities, lambda r: r.abs()), (self.inequalities, lambda g: (-g).clamp(min=0))):
            for name, r in terms.items():
                kind = name.split(":")[0]
                v = float(f(r).max()) if r.numel() else 0.0
                out[kind] = max(out.get(kind, 0.0), v)
        return out


def param(problem: Problem, params: torch.Tensor, name: str) -> torch.Tensor:
    off, size = problem.params[name]
    return params[off:off + size]


@lru_cache(maxsize=256)
def _basis(t: tuple, t0: float, t1: float, fractions: tuple):
    # a solve evaluates every curve at the same times hundreds of times (the basis is a Python loop)
    return tuple(torch.as_tensor(a) for a in curve_basis(np.asarray(t), t0, t1, fractions))


def curve(t, t0: float, t1: float, p: torch.Tensor, m_in: torch.Tensor, m_out: torch.Tensor,
          fractions=(0.0, 1 / 3, 2 / 3, 1.0)) -> torch.Tensor:
    """Figure 6's curve (:func:`~.terms.curve_basis`) at times t (F,) for knot values p (4, 3) and
    end slopes m_in, m_out (3,): (F, 3)."""
    H, h_in, h_out = _basis(tuple(map(float, t)), float(t0), float(t1), tuple(fractions))
    return H.T @ p + constant(h_in[:, None] * m_in + h_out[:, None] * m_out, p)


# A term's constant tensors (indices, values, times), made once per term object: a solve
# evaluates the same problem hundreds of times, and the conversions were a third of an
# evaluation. Terms are frozen, so a term object's constants never change given the problem's
# frame rate and parameter layout (the context, checked too); keyed by id with the term kept, so
# an id cannot be reused while its entry lives.
_CONSTANTS: dict[int, tuple] = {}
_GROUPS: dict[int, tuple] = {}


def _context(problem: Problem) -> tuple:
    return problem.fps, tuple(problem.params.items())


def _constants(key, make, context=None):
    hit = _CONSTANTS.get(id(key))
    if hit is None or hit[0] is not key or hit[1] != context:
        if len(_CONSTANTS) > 20000:                 # a long notebook session: start again
            _CONSTANTS.clear()
        hit = _CONSTANTS[id(key)] = (key, context, make())
    return hit[2]


def sketch_points(problem: Problem) -> torch.Tensor:
    """The mass points (3, 4, B, T) of the sketch's poses, against which the mass displacement
    objective measures the motion (kept per sketch array)."""
    def make():
        with torch.no_grad():
            qs = torch.as_tensor(problem.q_sketch, dtype=torch.float64)
            return mass_points(problem.character, world_states_by_level(problem.character, qs).X)
    return _constants(problem.q_sketch, make)


def _group(terms: tuple, make, context):
    """``make(terms)`` for terms evaluated together, kept with the first term (the same terms
    in the same order, and the context, checked)."""
    hit = _GROUPS.get(id(terms[0]))
    if hit is None or hit[0] != terms or hit[1] != context:
        if len(_GROUPS) > 20000:
            _GROUPS.clear()
        hit = _GROUPS[id(terms[0])] = (terms, context, make(terms))
    return hit[2]


def _param_index(problem: Problem, names) -> torch.Tensor:
    """(n, size) positions in params of each named block (blocks of one size)."""
    return _long([problem.params[nm][0] + np.arange(problem.params[nm][1]) for nm in names])


def _long(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, dtype=np.int64))


def _f64(x) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, dtype=np.float64))


def _flight_times(at, start, fps):
    """A flight term's rows (frames or intervals), their times tau (F, 1) since ``start`` (s;
    an interval's time is its middle) and g tau^2 (F, 3)."""
    f = np.asarray(at)
    tau = _f64((f - start) / fps)[:, None]
    return _long(f), tau, torch.as_tensor(GRAVITY, dtype=torch.float64) * tau ** 2


def _curve_tables(t: GroundMomentum, fps: float):
    """A ground curve's intervals, its basis H (4, F) at their middles and the end slopes' part."""
    mid = (np.asarray(t.intervals) + 0.5) / fps
    H, h_in, h_out = curve_basis(mid, mid[0], mid[-1], t.knots)
    return _long(t.intervals), _f64(H), _f64(h_in[:, None] * np.asarray(t.slope_in) + h_out[:, None] * np.asarray(t.slope_out))


def _contact_residuals(problem: Problem, X: torch.Tensor, pos, like: torch.Tensor) -> dict:
    """Every :class:`ContactPoint`'s residual (body point minus its world point, (F, 3) per term
    flattened) from one gather over all terms: a problem has dozens of them, and each torch op
    costs as much under the solver's vmapped forward mode as a whole batch."""
    terms = tuple(t for t in problem.equalities if isinstance(t, ContactPoint))
    if not terms:
        return {}

    def make(ts):                               # the gather's tables
        sizes = [len(t.frames) for t in ts]
        return (sizes, _long(np.repeat([t.body for t in ts], sizes)), _long(np.concatenate([t.frames for t in ts])),
                _f64(np.repeat([(*t.local, 1.0) for t in ts], sizes, axis=0)),
                _f64(np.repeat([t.world for t in ts], sizes, axis=0)))
    sizes, bodies, frame, loc, world = _group(terms, make, None)
    body = torch.as_tensor(pos)[bodies]
    r = (X[:, :, body, frame].permute(2, 0, 1) @ loc[:, :, None])[..., 0] - constant(world, like)   # (R, 3)
    return {t.name: piece.reshape(-1) for t, piece in zip(terms, torch.split(r, sizes))}


def _pressure(problem, t, q, params, com):
    """:class:`CenterOfPressure`'s rows (>= 0 where met), interval by interval."""
    f, Hd, ramp, box = _constants(t, lambda: (_long(t.intervals), *map(_f64, t.tables(problem.fps)), _f64(t.bounds)),
                                  problem.fps)
    dlin = Hd.T @ param(problem, params, t.linear).reshape(4, 3) + constant(ramp, q)
    tau = Hd.T @ param(problem, params, t.angular).reshape(4, 3)
    c = 0.5 * (com[f] + com[f + 1])
    rows = pressure_rows(c.unbind(1), dlin.unbind(1), tau.unbind(1), constant(box, q).unbind(1), t.floor,
                         -GRAVITY[1] * problem.character.total_mass)
    return torch.stack(rows, dim=1).reshape(-1)


def _held(rot, frames: torch.Tensor) -> torch.Tensor:
    """The rotations (3, 3, B, F) at ``frames`` from :func:`evaluate`'s (R, the frames it holds)."""
    R, held = rot
    return R[..., frames if held is None else torch.searchsorted(held, frames)]


def _segment_rotation(problem: Problem, t: SegmentRotation, rot, like: torch.Tensor) -> torch.Tensor:
    """:class:`SegmentRotation`'s rows from the bodies' world rotations (R (3, 3, B, K) level
    order, the frames it holds)."""
    f, lvl, a, b = _constants(t, lambda: (_long(t.intervals), tables(problem.character).perm[list(t.bodies)],
                                          *map(_f64, t.coefficients())))
    R0, R1 = _held(rot, f)[:, :, lvl], _held(rot, f + 1)[:, :, lvl]
    tr = (R0 * R1).sum((0, 1))                                           # (J, F): tr(R_t^T R_t+1)
    return (constant(a[:, None], like) * tr - constant(b[:, None], like)).T.reshape(-1)


def theta_over_sin(c: torch.Tensor) -> torch.Tensor:
    """theta / sin(theta) from c = cos(theta): its series near 0
    (:func:`~.terms.theta_over_sin_series`), the closed form elsewhere (each branch fed inputs
    where it is finite, so neither mode of differentiation meets a NaN); numbers enter as
    :func:`constant` duals (native under the solver's forward mode)."""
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


def spin_constants(problem: Problem, t: FlightSpin):
    """A :class:`FlightSpin` term's frames (F,) and its bodies' covariances and inertias as
    (3, 3, B, 1) tensors, level order."""
    def make():
        order = tables(problem.character).level_order.numpy()
        cov, inertia = spin_tables(problem.character)
        return (_long(t.frames),) + tuple(_f64(x[order]).permute(1, 2, 0)[..., None] for x in (cov, inertia))
    return _constants(t, make)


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


def _flight_spin(problem: Problem, t: FlightSpin, rot, like: torch.Tensor) -> torch.Tensor:
    """:class:`FlightSpin`'s rows from the bodies' world rotations (as :func:`_segment_rotation`)."""
    f, cov, inertia = spin_constants(problem, t)
    parts = spin_parts(_held(rot, f - 1), _held(rot, f), _held(rot, f + 1), cov, inertia, problem.fps, like)
    return parts.sum(1).T.reshape(-1)


def curve_shape(knots: torch.Tensor) -> torch.Tensor:
    """The shape conditions (>= 0) of a curve's knot values (..., 12): p1 - p2, d1 - d2 and
    -(p2 - p4)(p3 - p4) per component, (..., 9)."""
    p1, p2, p3, p4 = knots.reshape(*knots.shape[:-1], 4, 3).unbind(-2)
    return torch.cat([p1 - p2, (p1 - p2) - (p3 - p4), -(p2 - p4) * (p3 - p4)], dim=-1)


def _grouped(problem: Problem, q: torch.Tensor, params: torch.Tensor, mom) -> dict:
    """The rows of the small terms that come many to a problem, each kind in one batch (under
    the solver's vmapped forward mode every torch op costs about as much as a whole batch):
    the ground curves (:class:`GroundMomentum`), their ends (:class:`CurveEnd`), the soft
    keyframes (transition poses, rest poses) and the soft curve shapes, weight included. name ->
    rows, as the per-term code below would give them."""
    out, ctx = {}, _context(problem)
    curves = tuple(t for t in problem.equalities if isinstance(t, GroundMomentum))
    if curves:
        def make(ts):
            T1 = len(mom.linear)
            H = np.zeros((sum(len(t.intervals) for t in ts), 4 * len(ts)))
            rows, ramps, start = [], [], 0
            for i, t in enumerate(ts):
                f, Hi, ri = _curve_tables(t, problem.fps)
                H[start:start + len(f), 4 * i:4 * i + 4] = Hi.numpy().T
                rows.append(f.numpy() + (0 if t.quantity == "linear" else T1))
                ramps.append(ri.numpy())
                start += len(f)
            return (_param_index(problem, [t.param for t in ts]).reshape(-1, 3), _f64(H), _f64(np.concatenate(ramps)),
                    _long(np.concatenate(rows)), [3 * len(t.intervals) for t in ts])
        idx, H, ramps, f, sizes = _group(curves, make, ctx)
        p = params[idx]                                                   # (4 n, 3): the knots
        S = H @ p + constant(ramps, p)
        r = (torch.cat([mom.linear, mom.angular])[f] - S).reshape(-1)
        out.update(zip((t.name for t in curves), torch.split(r, sizes)))
    ends = tuple(t for t in problem.equalities if isinstance(t, CurveEnd))
    if ends:
        idx, value = _group(ends, lambda ts: (
            _long(np.concatenate([(problem.params[t.param][0] + np.arange(12))[t.entries] for t in ts])),
            _f64(np.concatenate([t.value for t in ts]))), ctx)
        r = params[idx] - constant(value, q)
        out.update(zip((t.name for t in ends), torch.split(r, [3] * len(ends))))
    keys = tuple(o for o in problem.objectives if isinstance(o, Keyframe))
    if keys:
        f, d, v, w, sizes = _group(keys, lambda ts: (
            _long(np.concatenate([o.frames for o in ts])), _long(np.concatenate([o.dofs for o in ts])),
            _f64(np.concatenate([o.values for o in ts])),
            _f64(np.concatenate([np.full(len(o.dofs), np.sqrt(o.weight)) for o in ts])), [len(o.dofs) for o in ts]), ctx)
        r = constant(w, q) * (q[f, d] - constant(v, q))
        out.update(zip((o.name for o in keys), torch.split(r, sizes)))
    shapes = tuple(o for o in problem.objectives if isinstance(o, CurveShape))
    if shapes:
        idx, units, w = _group(shapes, lambda ts: (
            _param_index(problem, [o.param for o in ts]), _f64(np.stack([o.units() for o in ts])),
            _f64([[np.sqrt(o.weight)] for o in ts])), ctx)
        r = constant(w, q) * torch.clamp(curve_shape(params[idx]) / constant(units, q), max=0.0)    # (n, 9)
        out.update(zip((o.name for o in shapes), r.unbind(0)))
    return out


def evaluate(problem: Problem, q: torch.Tensor, params: torch.Tensor, states: LevelStates | None = None,
             points: torch.Tensor | None = None, moments: Moments | None = None) -> Evaluation:
    """All terms of ``problem`` at poses q (T, n) and parameters (n_params,); ``states`` are the
    bodies' world transforms at q (:func:`world_states_by_level`), ``points`` their mass
    points (:func:`mass_points`) and ``moments`` the points' :func:`mass_moments`, when the
    caller has them (the solver differentiates these per-frame quantities separately)."""
    ch, fps = problem.character, problem.fps
    st = world_states_by_level(ch, q) if states is None else states   # one FK pass for all terms
    X, pos = st.X, tables(ch).perm if st.perm is None else st.perm   # body b: X[:, :, pos[b]] (3, 4, T)
    Y = points

    def all_points():
        if st.perm is not None:
            raise ValueError("mass points need every body's transform, the states hold some bodies only")
        return mass_points(ch, X)
    if moments is None:
        Y = all_points() if Y is None else Y
        moments = mass_moments(ch, Y)
    com, mom = moments.C.T, interval_momentum(ch, moments, fps)      # (T, 3); intervals (T - 1, 3)

    def rotations():
        """(R (3, 3, B, K), the frames it holds or None for all) for the terms that read turns."""
        if moments.R is not None:
            return moments.R, moments.R_frames
        if st.perm is not None:
            raise ValueError("terms that read how bodies turn need every body's rotation, the states hold some only")
        return X[:, :3], None
    g = torch.as_tensor(GRAVITY, dtype=q.dtype)
    eq, ineq, obj = {}, {}, {}
    contacts = _contact_residuals(problem, X, pos, q)
    grouped = _grouped(problem, q, params, mom)
    for t in problem.equalities:
        if isinstance(t, Keyframe):
            f, dofs, values = _constants(t, lambda: (_long(t.frames), _long(t.dofs), _f64(t.values)))
            r = q[f, dofs] - values
        elif isinstance(t, ContactPoint):
            r = contacts[t.name]
        elif isinstance(t, FlightCOM):
            c0, v0 = param(problem, params, t.param).reshape(2, 3)
            f, tau, fall = _constants(t, lambda: _flight_times(t.frames, t.frames[0], fps), fps)
            r = (com[f] - (c0 + tau @ v0[None] + constant(0.5 * fall, q))).reshape(-1)
        elif isinstance(t, FlightMomentum):
            v0 = param(problem, params, t.param)[3:6]
            f, tau, _ = _constants(t, lambda: _flight_times(t.intervals, t.first - 0.5, fps), fps)
            r = (mom.linear[f] - (v0 + constant(g * tau, q)) * constant(ch.total_mass, q)).reshape(-1)
        elif isinstance(t, FlightAngularMomentum):
            f = _constants(t, lambda: _long(t.intervals))
            r = (mom.angular[f] - param(problem, params, t.param)).reshape(-1)
        elif isinstance(t, (GroundMomentum, CurveEnd)):
            r = grouped[t.name]
        elif isinstance(t, FlightSpin):
            r = _flight_spin(problem, t, rotations(), q)
        elif isinstance(t, QuaternionNorm):
            cols = tables(ch).quat_cols
            r = ((q[:, cols] ** 2).sum(-1) - constant(1.0, q)).reshape(-1) if cols.numel() else q.new_zeros(0)
        else:
            raise NotImplementedError(f"the torch evaluator does not know the equality term {type(t).__name__}")
        eq[t.name] = r
    for t in problem.inequalities:
        if isinstance(t, GroundClearance):
            pts = _constants(t, lambda: homogeneous(_f64(t.points).reshape(-1, 3)))
            y = (pts @ X[1, :, int(pos[t.body])]).T                                  # (T, K) heights
            ineq[t.name] = (y - constant(t.lowest(), q)).reshape(-1)
        elif isinstance(t, BallLimit):
            cols, a, b = _constants(t, lambda: (_long(t.cols), *map(_f64, t.coefficients())))
            ineq[t.name] = (constant(a, q) * q[:, cols] ** 2 - constant(b, q)).reshape(-1)
        elif isinstance(t, CurveShape):
            ineq[t.name] = curve_shape(param(problem, params, t.param))
        elif isinstance(t, CenterOfPressure):
            ineq[t.name] = _pressure(problem, t, q, params, com)
        elif isinstance(t, SegmentRotation):
            ineq[t.name] = _segment_rotation(problem, t, rotations(), q)
        else:
            raise NotImplementedError(f"the torch evaluator does not know the inequality term {type(t).__name__}")
    qs = torch.as_tensor(problem.q_sketch, dtype=q.dtype)
    for o in problem.objectives:
        if isinstance(o, (Keyframe, CurveShape)):                     # soft keyframes, soft shapes (weighted)
            obj[o.name] = grouped[o.name]
            continue
        if isinstance(o, CenterOfPressure):
            obj[o.name] = constant(np.sqrt(o.weight), q) * torch.clamp(_pressure(problem, o, q, params, com), max=0.0)
            continue
        if isinstance(o, SegmentRotation):
            rows = _segment_rotation(problem, o, rotations(), q)
            obj[o.name] = constant(np.sqrt(o.weight), q) * torch.clamp(rows, max=0.0)
            continue
        if o.kind == "mass_displacement":
            Y = all_points() if Y is None else Y
            r = displacement_residuals(Y, constant(sketch_points(problem), q))
        elif o.kind == "dof_velocity":
            d = _constants(o, lambda: _long(o.dofs))
            r = q[1:, d] - q[:-1, d]
        elif o.kind == "sketch":
            d = _constants(o, lambda: _long(o.dofs))
            r = q[:, d] - constant(qs[:, d], q)
        elif o.kind == "static_balance":
            f, tgt = _constants(o, lambda: (_long(o.frames), _f64(o.target)[[0, 2]]))
            r = com[f][:, [0, 2]] - constant(tgt, q)
        else:
            raise NotImplementedError(f"the torch evaluator does not know the objective {o.kind!r}")
        obj[o.name] = (constant(np.sqrt(o.weight), q) * r).reshape(-1)
    return Evaluation(eq, ineq, obj)


def term_sizes(problem: Problem) -> tuple[dict, dict, dict]:
    """Rows per term name: equalities, inequalities, objective residuals (from one evaluation)."""
    ev = evaluate(problem, torch.as_tensor(problem.q_sketch), torch.zeros(problem.n_params, dtype=torch.float64))
    size = lambda d: {k: v.numel() for k, v in d.items()}  # noqa: E731
    return size(ev.equalities), size(ev.inequalities), size(ev.residuals)
