"""The torch solver: augmented-Lagrangian continuation with Levenberg-Marquardt / Gauss-Newton
steps on exact sparse Jacobians (:mod:`.residuals`), framed by feasibility projections; float64.

Phase 0 (off by default, ``project_start``) projects the start onto the constraints. Phase 1
minimizes, for a continuation stage with multipliers lambda (equalities c = 0), nu
(inequalities g >= 0, Powell-Hestenes-Rockafellar form) and penalty mu::

    Phi(z) = |r|^2 / 2 + lambda.c + mu/2 |c|^2 + mu/2 |min(0, g - nu/mu)|^2,

a sum of squares: each step solves (J^T W J + delta D) dz = -J^T W e with the block-banded
Gauss-Newton matrix (banded Cholesky and a Schur complement for the stage parameters,
:mod:`.linear`); delta is the Levenberg-Marquardt damping, adapted by the ratio of actual to
predicted decrease (a trial refused because its step activated inequality rows the model
lacked is solved again with them, :class:`_Remodel`). When a subproblem has settled (at most a
few steps, ended early when the merit stops falling) the multipliers are updated (first order)
if the violation fell by 4x, else mu grows tenfold. Gauss-Newton ignores the constraints'
curvature (multiplier times second derivatives), so phase 1 converges linearly near the end;
phase 2 therefore projects the iterate onto the constraints again (Levenberg-Marquardt on
``|c|^2 + |min(0, g)|^2``, a zero-residual problem where Gauss-Newton converges quadratically) to
the tolerances. DOF bounds (joint limits) hold throughout by an active set.
"""
from __future__ import annotations

import contextlib
import gc
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
import torch

from ..problem import Problem, evaluate
from .report import SolveReport, SolveResult, violated
from .linear import BandedSystem, Held, SparseLDL, single_blas_thread
from .residuals import Residuals

# physical tolerances per term kind, in the term's own units (m, rad, kg m/s, kg m^2/s; the
# curve shape's third row is a product of momenta). The flight COM tolerance keeps second
# differences of the COM within 1e-4 m/s^2 of g at 30 fps.
DEFAULT_TOLERANCES = {"keyframe": 1e-6, "contact": 1e-5, "flight_com": 2e-8, "flight_angmom": 1e-6,
                      "ground_linear": 1e-5, "ground_angular": 1e-6, "quaternion_norm": 1e-9,
                      "clearance": 1e-5, "curve_shape": 1e-3, "at_rest": 1e-6,
                      "ball_limit": 1e-6, "flight_spin": 1e-6, "segment_rotation": 1e-6, "sliding": 1e-5}


@dataclass
class SolveOptions:
    """Settings of :func:`solve_torch`. How each default was chosen, with its measurements:
    ``docs/solver-settings.md``.

    Attributes:
        max_iterations: accepted steps at most (60).
        tolerances: the largest violation per term kind that counts as feasible, in the terms'
            units (:data:`DEFAULT_TOLERANCES`).
        rel_gain: converged when near feasible and a step changes the objective by less than
            this fraction of it (3e-4).
        handover: the violation under which phase 1 may stop and the final projection take
            over (1e-2, the terms' units).
        mu0: the first penalty (2); it grows tenfold after each subproblem unless the
            violation fell 4x, when the multipliers move instead.
        mu_max: the largest penalty (1e5).
        inner_iterations: accepted steps per penalty at most (4).
        inner_gain: a penalty's subproblem ends early on a step that lowers the merit by less
            than this fraction of it (1e-2).
        damping: the first Levenberg-Marquardt damping delta of each subproblem (1e-3).
        refusal_factor: a refused trial multiplies the damping by this (10; must exceed 1).
        feasibility: the final projection's target for half the sum of the squared scaled
            violations (1e-11).
        restoration_steps: the final projection's steps at most (80).
        project_start: project the start onto the constraints first (False).
        geodesic: bend each step by its geodesic acceleration, one more evaluation and solve
            per trial (True).
        settle_undamped: settle only on steps taken with at most the first damping (True).
        remodel: solve a trial again at the same damping with the inequality rows its step
            crossed in the model, instead of damping it (True); an infeasible end is solved
            again without (:func:`solve_torch`).
        progress: show a tqdm bar (True).
        callback: ``callback(info: dict)`` after every iteration; returning True stops the
            solve (None).
    """
    max_iterations: int = 60
    tolerances: dict = field(default_factory=lambda: dict(DEFAULT_TOLERANCES))
    rel_gain: float = 3e-4
    handover: float = 1e-2
    mu0: float = 2.0
    mu_max: float = 1e5
    inner_iterations: int = 4
    inner_gain: float = 1e-2
    damping: float = 1e-3
    refusal_factor: float = 10.0
    feasibility: float = 1e-11
    restoration_steps: int = 80
    project_start: bool = False
    geodesic: bool = True
    settle_undamped: bool = True
    remodel: bool = True
    progress: bool = True
    callback: Callable | None = None

    def __post_init__(self):
        if not self.refusal_factor > 1.0:
            raise ValueError(f"refusal_factor must be > 1 (a refused trial must damp the next one more), "
                             f"got {self.refusal_factor!r}")

    @classmethod
    def tight(cls, **overrides) -> "SolveOptions":
        """The continuation of the cross-checks against IPOPT: mu from 10 to at most 1e3, five
        full steps per penalty (never ended early), stopped only when three undamped steps
        change the objective by under 1e-8 of it (:attr:`settle_undamped`), at most 600 steps.
        Slower and lower than the default, it ends near a KKT point: on the short jump of the
        tests 347 steps to IPOPT's minimum (1e-7); on the broad jump without the prior, its
        spine on the ball joints' limits, 561 steps (207 s) to 14.0791, KKT residual 1.3e-4 of
        the objective gradient, from where IPOPT (exact Hessian) converges in 39 iterations to
        within 2.8e-4; the default stops after 33 steps (2.8 s) at 14.81, 5.2% higher."""
        base = dict(max_iterations=600, rel_gain=1e-8, mu0=10.0, mu_max=1e3, inner_iterations=5, inner_gain=0.0,
                    settle_undamped=True)
        return cls(**{**base, **overrides})


# coordinates held beyond a factorization's own through its capacitance matrix (one solve each)
# before factorizing again: a factorization costs about 25 solves on the broad jump. The same
# iterates either way; at 32 instead of 16 the broad jump factorizes 50 times instead of 58
# (median of 6 alternating runs 1.90 s against 1.93; twist jumps 4.35 against 4.46)
HELD_MAX = 32


class _Solver:
    """One solve's fixed data: the residual map, its step space (:class:`.step_space.StepSpace`:
    quaternions move by rotation vectors, the rest by addition) and the bounds."""

    def __init__(self, problem: Problem):
        self.res = res = Residuals(problem)
        self.me, self.mi = res.me, res.mi
        self.space = res.space
        self.frame = res.space.frame
        self.Nt = res.space.Nt
        self.projections: list[dict] = []
        self.ldl = SparseLDL()          # symbolic analysis shared by this solve's sparse factorizations

    def split(self, vals):
        return self.res.split(vals.numpy() if isinstance(vals, torch.Tensor) else vals)

    def violation(self, vals) -> float:
        c, g, _ = self.split(vals)
        return max(float(np.abs(c).max(initial=0.0)), float((-g).max(initial=0.0)))

    def infeasibility(self, vals) -> float:
        c, g, _ = self.split(vals)
        return float(0.5 * (c @ c) + 0.5 * np.sum(np.minimum(0.0, g) ** 2))

    def pushed_out(self, z: np.ndarray, grad: np.ndarray) -> np.ndarray:
        """Step coordinates at a bound that the descent direction -grad pushes outwards."""
        down, up = self.space.box(z)
        return ((down >= -1e-15) & (grad > 0)) | ((up <= 1e-15) & (grad < 0))

    def damped_step(self, H, grad, z, delta, merit, phi0, accel=None, refusal: float = 10.0, refine=None):
        """Levenberg-Marquardt trials: solve, retract, accept when the actual decrease of
        ``merit`` is at least 1e-4 of the model's; each refusal multiplies delta by ``refusal``.
        With ``accel`` = (values at z, row weights of the model) each trial also tries the step
        bent by its geodesic acceleration and keeps the better of the two. With ``refine``
        (:class:`_Remodel`) a refused trial whose step the linearization says makes inactive
        inequality rows active is solved again, at the same damping, with them in the model
        (:data:`REMODELS` times at most per damping), and each damping starts again from the
        model at z: a remodelled model kept while the damping grows shortens the step until it
        leaves the joined rows inside, where their pull towards the bounds is no decrease of the
        merit at all (its predicted decrease turns negative), so every further trial was refused
        (on 4 jumps in a row: 10 trials, and the damping left at 2, three times in 39 steps).
        Returns (accepted, z trial, values there, actual / predicted decrease, delta)."""
        system = BandedSystem(H, self.frame, self.ldl)
        base = (H, grad, accel, system)
        remodels = levels = 0
        while levels < 10:
            d, factor = self.solve_step(system, grad, z, delta)
            zt = self.space.retract(z, d)
            if accel is None:
                vt = self.res(torch.as_tensor(zt))
            else:                               # with the midpoint the acceleration needs
                vt, vm = self.res.many([zt, self.space.retract(z, 0.5 * d)])
            phi1 = merit(vt)
            if accel is not None and np.isfinite(phi1):
                za, va, phia = self.accelerated(factor, accel, z, d, vt, vm.numpy(), merit)
                if phia < phi1:
                    zt, vt, phi1 = za, va, phia
            pred = -(grad @ d + 0.5 * d @ (H @ d)) - (refine.overcount(d) if refine is not None else 0.0)
            ratio = (phi0 - phi1) / pred if pred > 0 else -1.0
            if ratio > 1e-4 and np.isfinite(phi1):
                return True, zt, vt, ratio, delta
            better = refine(d) if refine is not None and remodels < REMODELS else None
            if better is not None:              # the step activated rows the model lacked: the
                remodels += 1                   # same damping again with them in the model
                H, grad, wc = better
                accel = (accel[0], wc) if accel is not None else None
                system = BandedSystem(H, self.frame, self.ldl)
                continue
            delta = max(delta * refusal, 1e-8)
            levels += 1
            if remodels:
                H, grad, accel, system = base
                refine.reset()
                remodels = 0
        return False, z, None, -1.0, delta

    def accelerated(self, factor, accel, z, d, vt, mid, merit):
        """The step d bent by its geodesic acceleration (Transtrum & Sethna 2012): with r_vv the
        residuals' second directional derivative along d (the second difference of the values
        at z, at the midpoint z + d/2, ``mid``, and at the trial z + d, ``vt``), a =
        -(H + delta D)^-1 J^T W r_vv with the step's own factorization, and the trial is z + d +
        a/2, kept only while |a| <= 0.375 |d|. Large penalties make the merit a narrow curved
        valley around the constraints, where a straight Gauss-Newton step must stay short.
        Returns (z trial, values, merit; inf when refused)."""
        lin, w = accel
        rvv = 4.0 * (np.asarray(vt) - 2.0 * mid + lin.values.numpy())
        a = factor.solve(-lin.rmatvec(w * rvv))
        if not np.linalg.norm(a) <= 0.375 * np.linalg.norm(d):
            return z, None, np.inf
        down, up = self.space.box(z)
        zt = self.space.retract(z, np.clip(d + 0.5 * a, down, up))
        vt = self.res(torch.as_tensor(zt))
        return zt, vt, merit(vt)

    def solve_step(self, system: BandedSystem, grad, z, delta):
        """Damped (Levenberg-Marquardt) Gauss-Newton step (H + delta D) d = -grad in step space,
        honouring the bounds by an active set: coordinates pushed outwards at a bound, or whose
        step would cross one, are fixed (at the bound) and the rest re-solved (a few more held
        through the capacitance matrix of the first factorization, :class:`.linear.Held`; many,
        by factorizing again). Returns the step and the last factorization."""
        H = system.H
        down, up = self.space.box(z)
        fixed = self.pushed_out(z, grad)
        d_fix = np.zeros(self.Nt)
        diag = H.diagonal()
        damping = delta * np.maximum(diag, 1e-12 * max(1.0, float(np.abs(diag).max(initial=1.0))))
        factor = Held(system.factor(damping, fixed))
        for _ in range(6):
            free = ~fixed
            held = np.flatnonzero(d_fix)             # H d_fix from the few columns it moves
            d = factor.solve(-grad - H[:, held] @ d_fix[held] if len(held) else -grad)
            d[fixed] = d_fix[fixed]
            cross = free & ((d < down) | (d > up))
            if not cross.any():
                return d, factor
            fixed = fixed | cross                # (the factorizations keep the set they were given)
            d_fix[cross] = np.where(d[cross] < down[cross], down[cross], up[cross])
            new = np.flatnonzero(cross)
            factor = factor.extend(new) if len(factor.extra) + len(new) <= HELD_MAX \
                else Held(system.factor(damping, fixed))
        return np.clip(d, down, up), factor

    def restore(self, z: np.ndarray, lin, steps: int, target: float, delta: float = 1e-8):
        """Levenberg-Marquardt on |c|^2 + |min(0, g)|^2 (zero residual at a feasible point, so
        Gauss-Newton converges fast) until the violation is below ``target``."""
        me, mo = self.me, self.res.mo
        t0, done, ended = time.perf_counter(), 0, "steps"
        for _ in range(steps):
            if self.violation(lin.values) <= target:
                ended = "target"
                break
            done += 1
            c, g, _ = self.split(lin.values)
            act = g < 0
            w = np.concatenate([np.ones(me), act.astype(float), np.zeros(mo)])
            e = np.concatenate([c, np.where(act, g, 0.0), np.zeros(mo)])
            grad = lin.rmatvec(w * e)
            H = lin.gauss_newton(w, self.res.curvature(z, w * e))
            ok, zt, _, ratio, delta = self.damped_step(H, grad, z, delta, self.infeasibility,
                                                       self.infeasibility(lin.values))
            if not ok:
                ended = "no decrease"
                break
            # a step that the model predicted to within 10% (Gauss-Newton near a feasible point)
            # drops the damping a hundredfold: the broad jump's projection 5 -> 4 steps
            delta = max(delta / (100 if ratio > 0.9 else 10), 1e-12) if ratio > 0.5 else delta
            z = zt
            lin = self.res.jacobian(z)
        if ended == "steps" and self.violation(lin.values) <= target:
            ended = "target"
        # why it ended ('target' reached, its 'steps' used up, or 'no decrease' in 10 damped trials)
        self.projections.append({"steps": done, "seconds": round(time.perf_counter() - t0, 3),
                                 "violation": self.violation(lin.values), "ended": ended})
        return z, lin


# refused trials of one step retried at one damping with the rows they activated
REMODELS = 2


class _Remodel:
    """The PHR term mu/2 |min(0, g - nu/mu)|^2 is quadratic only on the rows active at z; a step
    that carries inactive rows across their bound meets a penalty the model did not have, and a
    trial refused for it only raised the damping (on the child's broad jump each of the 26
    refused trials of its first 60 steps was refused so, mostly for ball-limit rows: the
    damping then sawed between 1e-3 and 1e-1 and the steps crawled). So, semismooth-Newton-like,
    the rows with g - nu/mu + (J d) < 0 under the refused step d join the model (weight mu, as
    the active ones) and the step is solved again. A joined row's quadratic counts
    mu/2 (g - nu/mu)^2 at d = 0 where Phi has nothing: :meth:`overcount` is what the predicted
    decrease must lose for it. The joined rows change only separable blocks, so the new
    Gauss-Newton matrix is the old one updated (:meth:`.linearization.Linearization.gauss_newton`)."""

    def __init__(self, lin, me, mi, ge, act, mu, model):
        self.lin, self.me, self.mi, self.ge, self.act0, self.mu = lin, me, mi, ge, act, mu
        self.act, self.model = act.copy(), model
        self._last = (None, None)

    def _jd(self, d):
        """J d on the inequality rows (kept for the last d: a refused trial's predicted decrease
        and its remodel read the same step)."""
        if self._last[0] is not d:
            self._last = (d, self.lin.matvec(d)[self.me:self.me + self.mi])
        return self._last[1]

    def __call__(self, d):
        """(H, grad, Gauss-Newton weights) of the model whose active rows are those active at z
        and those the step d carries across their bound (a row joined for an earlier step that
        this one leaves inside is dropped again: held in the model it would be pulled onto its
        bound like an equality), or None when that is the model d came from."""
        lin_g = self.ge + self._jd(d)
        # (a joined row that d leaves on its bound, lin_g ~ 0, stays: a tolerance of a tenth of
        # its way there keeps it from flipping in and out between rounds)
        act = self.act0 | (lin_g < 0) | (self.act & (lin_g < 0.1 * self.ge))
        if np.array_equal(act, self.act):
            return None
        self.act = act
        _, grad, wc, H = self.model(act)
        return H, grad, wc

    def reset(self):
        """Back to the rows active at z (a new damping's first trial)."""
        self.act = self.act0.copy()

    def overcount(self, d) -> float:
        added = self.act & ~self.act0
        if not added.any():
            return 0.0
        ge, lin_g = self.ge[added], self.ge[added] + self._jd(d)[added]
        return 0.5 * self.mu * float(np.sum(ge ** 2) - np.sum(np.maximum(0.0, lin_g) ** 2))


def solve_torch(problem: Problem, q0=None, params0=None, options: SolveOptions | None = None,
                multipliers=None) -> SolveResult:
    """Solve ``problem`` from q0 (default: the sketch) and params0 (default: fitted to the
    sketch); pass ``multipliers=state`` of a previous result with a warm start to resume the
    continuation where it ended. A solve with remodelled trials (``options.remodel``) that ends
    infeasible is solved again with damped trials only, whose result is kept when feasible (the
    remodelled trials take bolder steps, which can end in a basin the projection cannot leave)."""
    opt = options or SolveOptions()
    with single_blas_thread(), _cyclic_gc_paused():
        out = SolveResult(*_solve_torch(problem, q0, params0, opt, multipliers))
        if out.report.status != "infeasible" or not opt.remodel:
            return out
        again = SolveResult(*_solve_torch(problem, q0, params0, replace(opt, remodel=False), multipliers))
    if again.report.status == "infeasible":
        return out
    again.report.seconds += out.report.seconds
    again.report.message = ("the remodelled solve ended infeasible; solved again with damped trials"
                            + (f": {again.report.message}" if again.report.message else ""))
    return again


def _trend(objs: list, last: int = 10) -> str:
    """How the objective moved over the last steps (for a solve stopped at its cap: whether more
    iterations, SolveOptions(max_iterations=...), would still gain)."""
    if len(objs) < 2:
        return ""
    a, b = objs[-min(last, len(objs) - 1) - 1], objs[-1]
    steps = min(last, len(objs) - 1)
    return f"; the objective moved {100 * (b - a) / max(abs(a), 1e-12):+.2f}% over the last {steps} steps"


@contextlib.contextmanager
def _cyclic_gc_paused():
    """Python's cyclic garbage collector off for the solve (reference counting still frees
    everything the solve drops: its tensors and arrays form no cycles). A full collection walks
    every object of the process, 230,000 after importing torch, scipy and scikit-learn: 86 ms of
    the broad jump's 2.1 s, once per solve."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def _solve_torch(problem: Problem, q0, params0, options: SolveOptions | None, multipliers):
    opt = options or SolveOptions()
    t_start = time.perf_counter()
    state = multipliers or {}
    S = _Solver(problem)
    res, me, mi = S.res, S.me, S.mi
    if state and (len(state.get("lambda", ())) != me or len(state.get("nu", ())) != mi):
        # the edit changed the constraints (a keyframe made hard, say): the multipliers belong to
        # other rows, so the continuation starts afresh from the previous motion
        state = {}
    lam = np.array(state.get("lambda", np.zeros(me)), dtype=np.float64)
    nu = np.array(state.get("nu", np.zeros(mi)), dtype=np.float64)
    mu = float(state.get("mu", opt.mu0))
    tol = {**DEFAULT_TOLERANCES, **opt.tolerances}
    z = S.space.start(res.join(*problem.start_point(q0, params0)).numpy())

    def merit(vals):
        c, g, r = S.split(vals)
        return float(0.5 * (r @ r) + lam @ c + 0.5 * mu * (c @ c)
                     + 0.5 * mu * np.sum(np.minimum(0.0, g - nu / mu) ** 2))

    def kinds_of(lin):
        kinds = res.max_violation(lin.values.numpy())
        return kinds, violated(kinds, tol)

    bar = None
    if opt.progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=opt.max_iterations, desc="synthesize (torch)", leave=False)
    history, status, message = [], "max_iterations", ""
    delta = opt.damping
    it = inner = 0
    stat, objs, trusted = np.inf, [], []        # objs: the objective before the first step and after each
    try:
        lin = res.jacobian(z)
        if opt.project_start and not multipliers:    # phase 0: the start projected onto the constraints
            z, lin = S.restore(z, lin, opt.restoration_steps, opt.feasibility)
        viol_ref = max(S.violation(lin.values), 1e-8)
        while it < opt.max_iterations:
            it += 1
            c, g, r = S.split(lin.values)
            if not objs:
                objs.append(float(r @ r))
            ge = g - nu / mu
            act = ge < 0

            def model(act):
                """Phi's Gauss-Newton model with the inequality rows ``act`` active: the row
                weights and residuals, the gradients of its objective part and of Phi (one
                product), the weights of the Gauss-Newton matrix (the equality rows' mu joins
                the banded product) and the matrix."""
                w = np.concatenate([np.zeros(me), np.where(act, mu, 0.0), np.ones(len(r))])
                e = np.concatenate([np.zeros(me), np.where(act, ge, 0.0), r])
                both = lin.rmatvec(np.stack([w * e, w * e + np.concatenate([lam + mu * c, np.zeros(len(w) - me)])], 1))
                wc = w.copy()
                wc[:me] = mu
                return both[:, 0], both[:, 1], wc, lin.gauss_newton(wc, res.curvature(z, w * e))

            grad_f, grad, wc, H = model(act)
            stat = float(np.abs(np.where(S.pushed_out(z, grad), 0.0, grad)).max(initial=0.0)) / \
                (1.0 + float(np.abs(grad_f).max(initial=0.0)))
            phi0 = merit(lin.values)
            refine = _Remodel(lin, me, mi, ge, act, mu, model) if opt.remodel else None
            accepted, zt, _, ratio, delta = S.damped_step(H, grad, z, delta, merit, phi0,
                                                          (lin, wc) if opt.geodesic else None, opt.refusal_factor,
                                                          refine)
            settled = False
            if accepted:
                delta = max(delta / 4, 1e-12) if ratio > 0.75 else delta * 4 if ratio < 0.25 else delta
                z = zt
                lin = res.jacobian(z)
                inner += 1
                settled = opt.inner_gain > 0 and phi0 - merit(lin.values) < opt.inner_gain * abs(phi0)
            viol = S.violation(lin.values)
            if not accepted or inner >= opt.inner_iterations or viol <= 0.25 * viol_ref or settled:
                if viol <= 0.25 * viol_ref or mu >= opt.mu_max:
                    c1, g1, _ = S.split(lin.values)
                    lam = lam + mu * c1
                    nu = np.maximum(0.0, nu - mu * g1)
                    viol_ref = viol
                else:
                    mu = min(10 * mu, opt.mu_max)
                inner = 0
            r1 = S.split(lin.values)[2]
            obj = float(r1 @ r1)
            kinds, bad = kinds_of(lin)
            info = {"iteration": it, "objective": obj, "violation": viol, "mu": mu, "delta": delta,
                    "stationarity": stat, "violations": kinds, "seconds": time.perf_counter() - t_start}
            history.append({k: v for k, v in info.items() if k != "violations"})
            if bar is not None:
                bar.update(1)
                bar.set_postfix(obj=f"{obj:.4g}", viol=f"{viol:.1e}", mu=f"{mu:.0e}")
            if opt.callback is not None and opt.callback(info):
                status = "stopped"
                break
            # near feasible and the objective settled (three small steps, or, as the multiplier
            # updates make it swing by about 1e-4 a step, two-step means that no longer move):
            # hand over to the projection
            objs.append(obj)
            # (with settle_undamped a change is small only when the model was trusted: a tiny step
            # under heavy damping, after trials refused, says the model is off there, not that the
            # objective settled)
            trusted.append(delta <= opt.damping or not opt.settle_undamped)
            small = len(objs) >= 4 and all(trusted[-3:]) and all(abs(a - b) < opt.rel_gain * max(a, 1e-12)
                                                                  for a, b in zip(objs[-4:], objs[-3:]))
            steady = len(objs) >= 5 and all(trusted[-4:]) and abs(objs[-1] + objs[-2] - objs[-3] - objs[-4]) < \
                opt.rel_gain * (objs[-3] + objs[-4])
            if viol <= opt.handover and (small or steady):
                status = "converged"
                break
        if status in ("converged", "max_iterations"):
            z, lin = S.restore(z, lin, opt.restoration_steps, opt.feasibility)
            kinds, bad = kinds_of(lin)
            if bad:
                ended = S.projections[-1]["ended"]
                status, message = "infeasible", (f"the projection onto the constraints failed ({ended}): "
                                                 + ", ".join(bad))
    except KeyboardInterrupt:
        status, message = "interrupted", "interrupted by the user (Ctrl-C); the last accepted iterate is returned"
    finally:
        if bar is not None:
            bar.close()
    q, params = res.split_z(torch.as_tensor(z))
    ev = evaluate(problem, q, params)
    kinds = ev.max_violation()
    bad = violated(kinds, tol)
    if status == "max_iterations" and not message:
        message = f"stopped after {it} iterations" + (f"; above tolerance: {', '.join(bad)}" if bad else
                                                      "; the motion meets every constraint" + _trend(objs))
    report = SolveReport(backend="torch", status=status, iterations=it, seconds=time.perf_counter() - t_start,
                         objective=float(ev.objective), objective_terms={k: float(v) for k, v in ev.objectives.items()},
                         violations=kinds, violated=bad, tolerances=tol,
                         rows={"equality_rows": me, "inequality_rows": mi, "objective_rows": res.mo},
                         history=history, message=message, stationarity=stat, projections=S.projections)
    return q.numpy().copy(), params.numpy().copy(), report, {"lambda": lam, "nu": nu, "mu": mu}
