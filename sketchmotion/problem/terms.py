"""The spacetime problem as data (paper, sections 6-8): variables and named terms.

A :class:`Problem` lists its unknowns (the poses ``q[T, n]`` and per-stage momentum parameters)
and its terms, each plain data with the frames it touches. Nothing here knows about a solver;
:mod:`sketchmotion.problem.torch_eval` evaluates the terms with torch (a CasADi evaluator can
read the same data).

Equalities (residual = 0): keyframes, positional contact points, flight COM parabola
(``C(q_t) = c0 + v0 tau + g tau^2 / 2`` at the flight's frames), flight angular momentum
(``L_t = L``), ground-stage momentum curves (``P_t = S(t; p1..p4)``, figure 6); the momenta are
those of the intervals between neighbouring frames (:func:`~sketchmotion.kinematics.interval_momentum`).
Inequalities (g >= 0): ground clearance of sole points, ball-joint rotation limits, the
curve-shape conditions, the ground stages' centre of pressure over their support. Objective
terms (weighted sums of squares): mass displacement from the sketch's poses, DOF velocity,
closeness to the sketch's DOFs, static balance, and the soft forms of the keyframes, the curve shapes
and the centre of pressure.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..kinematics.momentum import GRAVITY  # noqa: F401  (the terms' gravity; problem re-exports it)


@dataclass(frozen=True)
class Keyframe:
    """q[frame, dof] = value for each (frame, dof, value). Listed among the equalities it is hard;
    listed among the objectives it is soft: ``weight`` times the squared differences."""
    name: str
    frames: tuple[int, ...]
    dofs: tuple[int, ...]
    values: tuple[float, ...]
    hard: bool = True
    weight: float = 1.0


@dataclass(frozen=True)
class ContactPoint:
    """The body point ``local`` (body frame) stays at ``world`` over ``frames`` (positional)."""
    name: str
    body: int
    local: tuple[float, float, float]
    world: tuple[float, float, float]
    frames: tuple[int, ...]


@dataclass(frozen=True)
class FlightCOM:
    """COM on a parabola over the flight ``frames``; parameter ``param`` = (c0 (3), v0 (3)) at
    the stage's first frame."""
    name: str
    frames: tuple[int, ...]
    param: str


@dataclass(frozen=True)
class FlightMomentum:
    """Linear momentum ``P_t = M (v0 + g (t + 1/2 - first) / fps)`` over the ``intervals`` next
    to the flight that starts at frame ``first`` (interval t: frames t, t + 1; see
    :func:`~sketchmotion.kinematics.interval_momentum`), the ones that span its take-off and
    touch-down; parameter ``param`` as :class:`FlightCOM`'s. The value half of the C1 continuity
    between a flight and its neighbouring ground curves (without it the takeoff impulse could
    hide between two frames)."""
    name: str
    intervals: tuple[int, ...]
    first: int
    param: str
    scale: float = 1.0


@dataclass(frozen=True)
class FlightAngularMomentum:
    """Constant angular momentum about the COM over ``intervals`` (those of a flight and the two
    that span its ends); parameter ``param`` = L (3). ``scale`` (kg m^2/s) divides the residual
    for solvers (see :func:`row_scales`)."""
    name: str
    intervals: tuple[int, ...]
    param: str
    scale: float = 1.0


@dataclass(frozen=True)
class FlightSpin:
    """At each flight frame t in ``frames`` (with both neighbours), the angular momentum read
    rigidly about the frame (each body's COM and orientation by central differences: the spin
    ``R_t I_b R_t^T log(R_{t+1} R_{t-1}^T) / 2h``) equals the average of the interval momenta on
    either side (the mass points moving straight), which the flight holds at its L. The COMs'
    parts agree by construction, so the rows (3 per frame) are the spins' difference,
    ``sum_b (R_t I_b R_t^T Lambda_b / 2 - (vee(A_{t-1}) + vee(A_t)) / 2) fps`` with
    ``A_s = R_{s+1} S_b R_s^T - R_s S_b R_{s+1}^T`` (S_b the mass covariance about the body's
    COM). Two discretisations then read the same constant L: one that straight-line mass points
    satisfy while limbs whip round between frames no longer does. ``scale`` as
    :class:`FlightAngularMomentum`'s."""
    name: str
    frames: tuple[int, ...]
    scale: float = 1.0


def theta_over_sin_series(u, k=float):
    """theta / sin(theta) for small ``u = 1 - cos(theta)`` (below 1e-2: error under 1e-12),
    plain arithmetic for torch tensors and CasADi expressions alike; ``k`` makes each number a
    constant of u's kind (the torch evaluator's forward-mode duals)."""
    return k(1.0) + u * (k(1 / 3) + u * (k(2 / 15) + u * (k(2 / 35) + u * k(8 / 315))))


SERIES_BELOW = 1e-2          # u = 1 - cos(theta) under which theta / sin(theta) is its series
COS_FLOOR = -0.99            # cos(theta) floor (172 degrees): theta / sin(theta) grows without bound at 180


@dataclass(frozen=True)
class GroundMomentum:
    """Linear (``quantity='linear'``) or angular momentum over a constrained stage's ``intervals``
    follows the curve S of figure 6: a C1 piecewise cubic through knots p1..p4 at the fractions
    ``knots`` of the time from the first interval's middle to the last's (the paper's figure:
    start, 1/3, 2/3, end), flat at p2 and p3, with end slopes ``slope_in``/``slope_out`` (M g
    next to flight for linear momentum, 0 for angular, 0 at the ends of the motion). Next to a
    flight the stage's intervals include the one that spans the take-off or touch-down, which
    the flight's terms share (the continuity). ``param`` = (p1..p4) x 3."""
    name: str
    intervals: tuple[int, ...]
    quantity: str
    param: str
    slope_in: tuple[float, float, float]
    slope_out: tuple[float, float, float]
    scale: float = 1.0
    knots: tuple[float, float, float, float] = (0.0, 1 / 3, 2 / 3, 1.0)


@dataclass(frozen=True)
class CurveEnd:
    """A :class:`GroundMomentum` curve's first (``end='first'``: p1) or last (``'last'``: p4)
    knot equals ``value`` (3,): a motion that begins or ends on the ground begins or ends at rest
    (with the curve's zero end slope, at rest and not yet accelerating). ``scale`` as the curve's."""
    name: str
    param: str
    end: str
    value: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: float = 1.0

    @property
    def entries(self) -> slice:
        """The knot's place in the curve's parameter block (p1..p4, 3 each)."""
        return slice(0, 3) if self.end == "first" else slice(9, 12)


@dataclass(frozen=True)
class QuaternionNorm:
    """Every quaternion joint stays unit length at every frame (its scale is otherwise a free
    direction of the problem: the kinematics normalize)."""
    name: str


@dataclass(frozen=True)
class BallLimit:
    """Each ball joint whose quaternion's w sits in column ``cols[j]`` rotates at most
    ``max_angles[j]`` (rad) from its zero pose at every frame: ``(cos th - cos m) / sin m >= 0``
    with ``cos th = 2 w^2 - 1`` on the unit quaternion, smooth everywhere (the angle itself is not
    at th = 0) and about ``m - th`` radians near the bound."""
    name: str
    cols: tuple[int, ...]
    max_angles: tuple[float, ...]

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """(a, b) (J,): the rows are ``a w^2 - b``."""
        m = np.asarray(self.max_angles, dtype=np.float64)
        return 2.0 / np.sin(m), (1.0 + np.cos(m)) / np.sin(m)


@dataclass(frozen=True)
class SegmentRotation:
    """Each body ``bodies[j]`` turns at most ``max_angles[j]`` (rad, its world orientation) between
    the two frames of every interval in ``intervals`` (interval t: frames t, t + 1). The rows,
    interval by interval and body by body, are ``(cos th - cos m) / sin m >= 0`` with
    ``cos th = (tr(R_t^T R_{t+1}) - 1) / 2``: smooth everywhere and about ``m - th`` radians near
    the bound. It keeps the frames a fine enough sampling of the motion for the interval momentum
    to mean what it says (:mod:`sketchmotion.kinematics.between`). Listed among the inequalities
    it is hard; among the objectives it is soft: ``weight`` times the squared shortfalls."""
    name: str
    intervals: tuple[int, ...]
    bodies: tuple[int, ...]
    max_angles: tuple[float, ...]
    weight: float = 1.0

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """(a, b) (J,): the rows are ``a tr(R_t^T R_{t+1}) - b``."""
        m = np.asarray(self.max_angles, dtype=np.float64)
        return 0.5 / np.sin(m), (0.5 + np.cos(m)) / np.sin(m)


@dataclass(frozen=True)
class GroundClearance:
    """Sole points (body frame, (K, 3)) stay above the floor y = ``floor`` at every frame, and
    ``margin[t]`` above it where a margin is given (one per frame: the clearance of a foot the
    sketch swings through a ground stage, ``build.SWING_CLEARANCE``)."""
    name: str
    body: int
    points: tuple[tuple[float, float, float], ...]
    floor: float = 0.0
    margin: tuple[float, ...] = ()

    def lowest(self) -> np.ndarray:
        """The lowest height allowed, broadcasting against heights (T, K): () or (T, 1)."""
        if not self.margin:
            return np.asarray(self.floor, dtype=np.float64)
        return self.floor + np.asarray(self.margin, dtype=np.float64)[:, None]


@dataclass(frozen=True)
class CurveShape:
    """The shape inequalities of a :class:`GroundMomentum` curve, per component: p2 < p1,
    d1 = p1 - p2 > d2 = p3 - p4, and p2, p3 on opposite sides of p4. ``scale`` is the curve's
    momentum unit (the first six rows are divided by it for solvers, the products by its square).
    Listed among the inequalities it is hard; among the objectives it is soft: ``weight`` times
    the squared shortfalls in those units (the default: see ``build_problem``)."""
    name: str
    param: str
    scale: float = 1.0
    weight: float = 1.0

    def units(self) -> np.ndarray:
        return np.repeat([self.scale, self.scale, self.scale ** 2], 3)


@dataclass(frozen=True)
class CenterOfPressure:
    """The centre of pressure that a ground stage's momentum curves imply lies over its support
    on each of the ``intervals`` (interval t: frames t, t + 1): with the ground force
    ``F = dS_linear/dt - M g`` and the torque about the COM ``dS_angular/dt`` at the interval's
    middle (the curves :class:`GroundMomentum` gives, parameters ``linear`` and ``angular``),
    the point of the floor (height ``floor``) through which F gives that torque lies in the box
    ``bounds`` (x_lo, x_hi, z_lo, z_hi per interval, world), and F pushes (F_y >= 0). Rows per
    interval (>= 0, metres: multiplied by F_y / (M |g|)): the four box sides, then F_y / (M |g|).
    Listed among the inequalities it is hard; among the objectives it is soft: ``weight`` times
    the squared shortfalls (``weights['pressure']``, off by default: see ``build_problem``). The
    paper's momentum curves alone let the push come from behind the heels (the broad jump's:
    the implied centre of pressure 38 cm behind the feet's centre, a 26 cm foot)."""
    name: str
    intervals: tuple[int, ...]
    linear: str
    angular: str
    bounds: tuple[tuple[float, float, float, float], ...]
    span: tuple[float, float]            # the curves' first and last interval middles (s)
    knots: tuple[float, float, float, float]
    slope_in: tuple[float, float, float]  # the linear curve's end slopes (the angular one's are 0)
    slope_out: tuple[float, float, float]
    floor: float = 0.0
    weight: float = 1.0          # listed among the objectives: soft, weight times the squared shortfalls

    def tables(self, fps: float):
        """The curves' derivative map at the intervals' middles: Hd (4, F), and the linear
        curve's slope part (F, 3)."""
        mid = (np.asarray(self.intervals) + 0.5) / fps
        Hd, h_in, h_out = curve_basis(mid, *self.span, self.knots, derivative=True)
        return Hd, h_in[:, None] * np.asarray(self.slope_in) + h_out[:, None] * np.asarray(self.slope_out)


def pressure_rows(c, dlin, tau, bounds, floor: float, Mg: float) -> list:
    """:class:`CenterOfPressure`'s five rows from components (x, y, z) of the COM ``c``, of the
    linear curve's derivative ``dlin`` (gravity not in it) and of the torque ``tau``, and the
    box sides ``bounds`` (x_lo, x_hi, z_lo, z_hi); ``Mg`` = M |g|. Plain arithmetic, so torch
    tensors and CasADi expressions give the same rows. With d = (centre of pressure - c), on the
    floor: d x F = tau, so d_z = (d_y F_z - tau_x) / F_y and d_x = (tau_z + d_y F_x) / F_y."""
    (cx, cy, cz), (tx, _, tz), (xlo, xhi, zlo, zhi) = c, tau, bounds
    Fx, Fy, Fz = dlin[0], dlin[1] + Mg, dlin[2]
    dy = floor - cy
    ux, uz = tz + dy * Fx, dy * Fz - tx          # F_y times the centre of pressure's offset from c
    return [(Fy * (cx - xlo) + ux) / Mg, (Fy * (xhi - cx) - ux) / Mg,
            (Fy * (cz - zlo) + uz) / Mg, (Fy * (zhi - cz) - uz) / Mg, Fy / Mg]


@dataclass(frozen=True)
class Objective:
    """A weighted objective term. kind: 'mass_displacement' (kg m^2 per frame between the pose and
    the sketch's pose there),
    'dof_velocity' (rad^2 or m^2 per frame pair, DOFs in ``dofs``), 'sketch' (closeness to the
    sketch's q on ``dofs``), 'static_balance' (horizontal COM distance to ``target`` (m) over
    ``frames``)."""
    name: str
    kind: str
    weight: float
    frames: tuple[int, ...] = ()
    dofs: tuple[int, ...] = ()
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class Problem:
    """Unknowns: ``q`` (T, n) and the parameter vector laid out by ``params`` (name -> (offset,
    size)). ``q_sketch`` is the interpolated sketch, ``lower``/``upper`` the DOF bounds."""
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

    def row_scales(self, sizes: dict[str, int]) -> np.ndarray:
        """Per equality row, the unit that makes residuals comparable for a solver (metres and
        radians are 1; momentum terms carry their ``scale``), in term order; ``sizes`` maps term
        name -> residual length."""
        return np.concatenate([np.full(sizes[t.name], getattr(t, "scale", 1.0)) for t in self.equalities]) \
            if self.equalities else np.zeros(0)

    def inequality_scales(self, sizes: dict[str, int]) -> np.ndarray:
        """Per inequality row, its unit (as :meth:`row_scales`): metres for clearances, the curve's
        momentum unit for the first two shape conditions and its square for the third."""
        out = []
        for t in self.inequalities:
            if isinstance(t, CurveShape):
                out.append(t.units())
            else:
                out.append(np.ones(sizes[t.name]))
        return np.concatenate(out) if out else np.zeros(0)

    def summary(self) -> dict:
        count = lambda terms: {type(t).__name__: sum(type(u) is type(t) for u in terms) for t in terms}  # noqa
        return {"frames": self.n_frames, "dofs": self.q_sketch.shape[1], "variables": self.n_variables,
                "parameters": self.n_params, "equalities": count(self.equalities),
                "inequalities": count(self.inequalities), "objectives": [getattr(o, "kind", "soft_keyframe") for o in self.objectives],
                "stages": [(k, a, b) for k, a, b in self.stages]}


def rows_at(term) -> tuple[int, ...] | None:
    """Where a term's rows are: its ``frames``, or the ``intervals`` of a momentum term (interval
    t: frames t, t + 1), or None for a term over the whole motion or the parameters only."""
    return getattr(term, "frames", getattr(term, "intervals", None))


def curve_basis(t: np.ndarray, t0: float, t1: float, fractions=(0.0, 1 / 3, 2 / 3, 1.0), derivative: bool = False):
    """Figure 6's curve as a linear map of its knot values and end slopes: at times t (F,),
    ``S(t) = H.T @ knots + h_in slope_in + h_out slope_out`` with H (4, F), h_in, h_out (F,):
    a C1 piecewise cubic Hermite through knots at t0 + fractions (t1 - t0), flat at the two
    inner knots (the extremes p2, p3) and with the given slopes at the ends. With
    ``derivative`` the same map for dS/dt."""
    t = np.asarray(t, dtype=np.float64)
    knots = [t0 + f * (t1 - t0) for f in fractions]
    H = np.zeros((4, len(t)))
    h_in, h_out = np.zeros(len(t)), np.zeros(len(t))
    seg = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, 2)
    for i, (ti, j) in enumerate(zip(t, seg)):
        dt = knots[j + 1] - knots[j]
        s = (ti - knots[j]) / dt
        if derivative:
            H[j, i] += (6 * s ** 2 - 6 * s) / dt
            H[j + 1, i] += (6 * s - 6 * s ** 2) / dt
            if j == 0:
                h_in[i] = 3 * s ** 2 - 4 * s + 1
            if j == 2:
                h_out[i] = 3 * s ** 2 - 2 * s
            continue
        H[j, i] += 2 * s ** 3 - 3 * s ** 2 + 1
        H[j + 1, i] += -2 * s ** 3 + 3 * s ** 2
        if j == 0:
            h_in[i] = (s ** 3 - 2 * s ** 2 + s) * dt
        if j == 2:
            h_out[i] = (s ** 3 - s ** 2) * dt
    return H, h_in, h_out
