"""Constraint and stage detection on a motion (paper, section 4): the public entry point."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy.ndimage import gaussian_filter1d

from ..errors import SketchmotionError
from ..kinematics import forward_kinematics
from ..motion import Motion
from ..rotations import hemisphere_continuous, matrix_to_quat, quat_to_matrix
from .geometry import center_and_extent, set_distance, surface_samples
from .positional import positional_runs
from .result import Contact, Detection, Stage
from .sliding import choose_per_body, sliding_runs

_UP = np.array([0.0, 1.0, 0.0])


class DetectionError(SketchmotionError, ValueError):
    """Bad input to constraint detection (too few frames, unknown part, bad parameter)."""


def default_parts(character) -> list[str]:
    """Feet (with toes) and hands."""
    return character.bodies_of("foot", "toes", "hand")


def default_min_frames(fps: float) -> int:
    """n: at least 3 frames and at least 50 ms."""
    return max(3, int(round(0.05 * fps)))


def detect(motion: Motion, parts: list[str] | None = None, n: int | None = None, e: float = 0.02,
           ground: float | str | None = "auto", support_tol: float = 0.05, smooth: float = 0.0,
           noise_tol: bool = False) -> Detection:
    """Detect positional and sliding constraints and split the motion into stages.

    Parameters, as the paper names them: ``n`` minimal frames of a constraint (default
    :func:`default_min_frames`), ``e`` intersection tolerance in metres, ``parts`` the
    constrainable bodies (default: feet, toes and hands).

    Stages use the contacts that support the body: foot contacts within ``support_tol`` (m) of
    the floor, hand contacts anywhere (a bar) or on the floor (hands). ``ground`` is the floor
    height: a number, ``"auto"`` (estimated from the motion: the lowest geometry, robustly), or
    None (every contact supports). Noise handling: ``smooth`` (frames) applies a Gaussian filter
    of that standard deviation to the parts' world positions and rotations first, and
    ``noise_tol`` raises ``e`` to four times the measured frame-to-frame jitter of the parts when
    that is larger.
    """
    ch = motion.character
    T = motion.n_frames
    if T < 2:
        raise DetectionError(f"constraint detection needs at least 2 frames, the motion has {T}")
    if n is None:
        n = default_min_frames(motion.fps)
    if not isinstance(n, (int, np.integer)) or n < 2:
        raise DetectionError(f"n (minimal frames) must be a whole number >= 2, got {n!r}")
    if not (isinstance(e, (int, float)) and np.isfinite(e) and e > 0):
        raise DetectionError(f"e (intersection tolerance, m) must be a positive number, got {e!r}")
    if smooth < 0:
        raise DetectionError(f"smooth (frames) must be >= 0, got {smooth!r}")
    parts = list(parts) if parts is not None else default_parts(ch)
    unknown = [p for p in parts if p not in ch.body_names]
    if unknown:
        raise DetectionError(f"unknown body {unknown[0]!r} in parts; bodies of {ch.name!r}: "
                             f"{', '.join(ch.body_names)}")
    if not parts:
        raise DetectionError("no constrainable parts: give at least one body name")
    idx = [ch.body_index(p) for p in parts]
    bodies = [ch.bodies[i] for i in idx]
    with torch.no_grad():
        fk = forward_kinematics(ch, motion.tensor())
    R, p = fk.R.numpy()[:, idx], fk.p.numpy()[:, idx]
    if smooth > 0:
        R, p = _smooth(R, p, smooth)
    e_used = float(e)
    jitter = _jitter(p)
    if noise_tol:
        e_used = max(e_used, 4.0 * jitter)

    geo = [center_and_extent(b) for b in bodies]
    centers = np.array([g[0] for g in geo])
    extent = np.array([g[1] for g in geo])
    samples = [surface_samples(b) for b in bodies]
    floor = _floor(R, p, samples) if ground == "auto" else ground

    pos_runs = []
    for run in positional_runs(R, p, centers, extent, n, e_used):
        c = _positional_contact(run, bodies[run.body], R, p, samples[run.body], extent[run.body], e_used)
        if c is not None:
            pos_runs.append(_Held(run.body, run.first, run.last, c))

    # sliding (section 4.2) in order of decreasing restriction; a looser run that holds a chain
    # of short stricter ones replaces them (a slow glide is not a chain of point constraints)
    owner = np.concatenate([np.full(len(s), k) for k, s in enumerate(samples)])
    local = np.concatenate(samples)
    traj = np.einsum("tpij,pj->tpi", R[:, owner], local) + p[:, owner]
    on_floor = np.ones(traj.shape[:2], bool) if floor is None else traj[..., 1] - floor <= support_tol

    def slides(shape, blocked):
        # sliding needs a surface to slide on: the candidate point must be on the floor
        return choose_per_body(sliding_runs(traj, blocked[:, owner] | ~on_floor, n, e_used, shape), owner)

    def covering(runs_):
        cov = np.zeros((T, len(bodies)), bool)
        for r in runs_:
            cov[r.first:r.last + 1, r.body if isinstance(r, _Held) else int(owner[r.candidate])] = True
        return cov

    pos_runs = _absorb(pos_runs, slides("line", np.zeros((T, len(bodies)), bool)), owner)
    lines = slides("line", covering(pos_runs))
    lines = _absorb(lines, slides("plane", covering(pos_runs)), owner)
    planes = slides("plane", covering(pos_runs) | covering(lines))
    contacts = [h.contact for h in pos_runs]
    for shape, runs_ in (("line", lines), ("plane", planes)):
        for r in runs_:
            b = int(owner[r.candidate])
            axis = r.axis / np.linalg.norm(r.axis)
            contacts.append(Contact(bodies[b].name, "sliding", shape, r.first, r.last,
                                    _t(local[r.candidate]), None, _t(r.point), _t(axis), r.residual))

    contacts = [_with_support(c, bodies, floor, support_tol) for c in contacts]
    contacts.sort(key=lambda c: (c.first, c.body))
    stages = _stages(contacts, bodies, T, floor, support_tol)
    params = {"parts": parts, "n": int(n), "e": float(e), "e_used": e_used, "ground": floor,
              "support_tol": support_tol, "smooth": smooth, "noise_tol": noise_tol, "jitter_m": jitter}
    return Detection(tuple(contacts), tuple(stages), T, motion.fps, params)


@dataclass
class _Held:
    body: int
    first: int
    last: int
    contact: Contact


def _absorb(strict, loose, owner) -> list:
    """Drop the strict runs that lie in a chain (two or more, none covering half) inside one
    loose run of the same body; the loose run then stands for them."""
    def body(r):
        return r.body if isinstance(r, _Held) else int(owner[r.candidate])
    gone = set()
    for L in loose:
        inner = [i for i, s in enumerate(strict) if body(s) == body(L) and s.first >= L.first - 1
                 and s.last <= L.last + 1]
        if len(inner) >= 2 and max(strict[i].last - strict[i].first + 1 for i in inner) < 0.5 * (L.last - L.first + 1):
            gone.update(inner)
    return [s for i, s in enumerate(strict) if i not in gone]


def _t(v) -> tuple[float, float, float]:
    return tuple(float(x) for x in v)


def _positional_contact(run, body, R, p, samples, extent, e) -> Contact | None:
    Rs, ps = R[run.first, run.body], p[run.first, run.body]
    to_local = lambda x: Rs.T @ (x - ps)  # noqa: E731
    if run.dim == 3:
        # the whole body is still: a plane constraint on its lowest face, facing up
        world = np.einsum("ij,pj->pi", Rs, samples) + ps
        low = world[np.argmin(world[:, 1])]
        return Contact(body.name, "positional", "plane", run.first, run.last, _t(to_local(low)), _t(Rs.T @ _UP),
                       _t(low), _t(_UP), run.residual)
    axes_local = Rs.T @ run.axes if run.dim else np.zeros((3, 0))
    dist, on = set_distance(body, to_local(run.point), axes_local, extent)
    if dist > e:
        return None
    world_on = Rs @ on + ps
    if run.dim == 0:
        return Contact(body.name, "positional", "point", run.first, run.last, _t(on), None, _t(world_on), None,
                       run.residual)
    if run.dim == 1:
        d = run.axes[:, 0]
        return Contact(body.name, "positional", "line", run.first, run.last, _t(on), _t(Rs.T @ d), _t(world_on),
                       _t(d), run.residual)
    nrm = run.normal
    return Contact(body.name, "positional", "plane", run.first, run.last, _t(on), _t(Rs.T @ nrm), _t(world_on),
                   _t(nrm), run.residual)


def _with_support(c: Contact, bodies, floor, tol) -> Contact:
    seg = next(b.segment for b in bodies if b.name == c.body)
    on_floor = floor is None or c.world_point[1] - floor <= tol
    support = on_floor or seg == "hand"
    return replace(c, support=bool(support))


def _stages(contacts, bodies, T, floor, tol) -> list[Stage]:
    seg = {b.name: b.segment for b in bodies}
    feet = np.zeros(T, bool)
    hands_floor = np.zeros(T, bool)
    hands_up = np.zeros(T, bool)
    who: list[set] = [set() for _ in range(T)]
    for c in contacts:
        if not c.support:
            continue
        sl = slice(c.first, c.last + 1)
        if seg[c.body] in ("foot", "toes"):
            feet[sl] = True
        elif floor is None or c.world_point[1] - floor <= tol:
            hands_floor[sl] = True
        else:
            hands_up[sl] = True
        for f in c.frames:
            who[f].add(c.body)
    kind = np.where(feet, "ground", np.where(hands_floor, "hands", np.where(hands_up, "bar", "flight")))
    stages = []
    s = 0
    for t in range(1, T + 1):
        if t == T or (kind[t] == "flight") != (kind[s] == "flight"):
            ks = kind[s:t]
            k = "flight" if ks[0] == "flight" else max(("ground", "hands", "bar"), key=lambda x: np.sum(ks == x))
            bodies_in = sorted(set().union(*who[s:t]))
            stages.append(Stage(k, s, t - 1, tuple(bodies_in)))
            s = t
    return stages


def _floor(R, p, samples) -> float:
    """Floor height: a low percentile of the lowest geometry point over the frames."""
    lows = []
    for k, s in enumerate(samples):
        w = np.einsum("tij,pj->tpi", R[:, k], s) + p[:, k, None]
        lows.append(w[..., 1].min(axis=1))
    return float(np.percentile(np.min(lows, axis=0), 2))


def _jitter(p) -> float:
    """Frame-to-frame noise of the parts (m): the median second difference of body positions,
    divided by sqrt(6) (white noise of std s gives second differences of std s*sqrt(6))."""
    if len(p) < 3:
        return 0.0
    d2 = np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=-1)
    return float(np.median(d2) / np.sqrt(6))


def _smooth(R, p, sigma):
    """Gaussian smoothing in time of positions and (sign-continuous) quaternions."""
    ps = gaussian_filter1d(p, sigma, axis=0, mode="nearest")
    q = hemisphere_continuous(matrix_to_quat(R), axis=0)
    qs = gaussian_filter1d(q, sigma, axis=0, mode="nearest")
    qs /= np.linalg.norm(qs, axis=-1, keepdims=True)
    return quat_to_matrix(qs), ps
