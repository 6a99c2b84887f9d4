"""Constraint and stage detection on a motion (paper, section 4): the public entry point."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import gaussian_filter1d

from ..character.model import Capsule
from ..errors import DetectionError
from ..kinematics.chunked import world_states
from ..motion import Motion
from ..rotations_numpy import hemisphere_continuous, matrix_to_quat, quat_to_matrix
from .fall import com_heights, fitted_fall
from ..character.geometry import center_and_extent, surface_samples
from .geometry import set_distance, spread_subset
from .positional import positional_runs
from .result import Contact, Detection, Stage
from .sliding import choose_per_body, gliding, sliding_runs

_UP = np.array([0.0, 1.0, 0.0])


def default_parts(character) -> list[str]:
    """Feet, toes and hands: the first body of each such chain (not every finger bone), skipping
    zero-length helper bones (Character Creator's 'ShareBone' joints, whose only geometry is a
    3 cm sole stub) that have no geometry of their own. A hand or foot that is all shape and no
    bone (the DeepMimic humanoid's wrists: 8 cm spheres) counts."""
    seg = {b.name: b.segment for b in character.bodies}

    def has_geometry(b):
        ends = [np.asarray(c.offset) for c in character.children(b.name)] + [np.asarray(x) for _, x in b.sites]
        return any(np.linalg.norm(x) > 0.01 for x in ends) or any(_size(s) >= 0.04 for s in b.shapes)
    return [b.name for b in character.bodies if b.segment in ("foot", "toes", "hand")
            and (b.parent is None or seg[b.parent] != b.segment) and has_geometry(b)]


def _size(shape) -> float:
    """The largest dimension (m) of a capsule or box."""
    if isinstance(shape, Capsule):
        return float(np.linalg.norm(np.subtract(shape.p1, shape.p0)) + 2 * shape.radius)
    return float(2 * max(shape.half))


def default_min_frames(fps: float) -> int:
    """n: 50 ms of motion, and at least 2 frames (a sprint's ground contact lasts ~3 frames at 30 fps)."""
    return max(2, int(round(0.05 * fps)))


def detect(motion: Motion, parts: list[str] | None = None, n: int | None = None, e: float = 0.01,
           ground: float | str | None = "auto", support_tol: float = 0.05, min_hold: float = 0.3,
           smooth: float = 0.0, noise_tol: bool = False, keys=None) -> Detection:
    """Detect positional and sliding constraints and split the motion into stages.

    Parameters, as the paper names them: ``n`` minimal frames of a constraint (default
    :func:`default_min_frames`), ``e`` intersection tolerance in metres, ``parts`` the
    constrainable bodies (default: feet, toes and hands).

    Stages use the contacts that support the body (each contact's ``surface`` says what it rests
    on): foot and hand contacts within ``support_tol`` (m) of the floor; above it, those that
    last at least ``min_hold`` seconds (a swinging hand is briefly still at the end of each
    swing, a grip lasts): a hand held above the COM grips a bar (``surface`` None), and a foot
    held flat, its sole within 15 degrees of level, rests on a raised surface at its height (a
    step, a box; a hand still at the side of a standing body rests on nothing, and kinematics
    cannot tell it from a palm on a table, so raised surfaces carry feet). ``ground`` is the floor
    height: a number, ``"auto"`` (estimated from the motion: the lowest geometry, robustly), or
    None (every contact supports). Noise handling: ``smooth`` (frames) applies a Gaussian filter
    of that standard deviation to the parts' world positions and rotations first, and
    ``noise_tol`` raises ``e`` to four times the measured frame-to-frame jitter of the parts when
    that is larger.

    ``keys`` (a sketch's keyframe frames): a hand at the same place at consecutive keys, on the
    floor or above the COM, is held between them, though the interpolated sketch moves it in
    between (a swing keyed by its start and end: the sketch interpolates the root, not the
    circle about the grip).

    Each flight stage of 4 frames or more carries ``fall``, the COM's fitted vertical acceleration
    (:mod:`.fall`): a check from physics, not a part of detection. On captured motion a flight
    that does not fall at g is held up by something the detector cannot see.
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
    R, p = world_states(ch, motion.q, idx)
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
        for c in _positional_contacts(run, bodies[run.body], R, p, samples[run.body], extent[run.body], e_used, n):
            pos_runs.append(_Held(run.body, c.first, c.last, c))
    com_y = com_heights(motion)
    keyed = [] if keys is None else _keyed_holds(keys, R, p, centers, extent, bodies, samples, e_used, n, floor,
                                                 support_tol, com_y)
    pos_runs = [h for h in pos_runs if not any(k.body == h.body and k.first <= h.first and h.last <= k.last
                                               for k in keyed)] + keyed

    # sliding (section 4.2) in order of decreasing restriction; a looser run that holds a chain
    # of short stricter ones replaces them (a slow glide is not a chain of point constraints)
    cands = [spread_subset(s, 6) for s in samples]
    owner = np.concatenate([np.full(len(s), k) for k, s in enumerate(cands)])
    local = np.concatenate(cands)
    # part by part: gathering R[:, owner] would copy a rotation per candidate and frame
    traj = np.concatenate([np.einsum("tij,pj->tpi", R[:, k], c) + p[:, k, None] for k, c in enumerate(cands)], axis=1)
    # a sliding point is on the floor (within e): a foot skimming over it is swinging, not gliding
    on_floor = np.ones(traj.shape[:2], bool) if floor is None else traj[..., 1] - floor <= e_used

    def slides(shape, blocked):
        # sliding needs a surface to slide on: the candidate point must be on the floor
        runs_ = sliding_runs(traj, blocked[:, owner] | ~on_floor, n, e_used, shape)
        # a slide that begins or ends where a positional hold of its body does is that body
        # leaving or reaching the hold (a toe pushing off), a support only while it glides
        at_hold = [bool(held[max(r.first - 1, 0), owner[r.candidate]]
                        or held[min(r.last + 1, T - 1), owner[r.candidate]]) for r in runs_]
        kept = gliding([r for r, h in zip(runs_, at_hold) if h], traj, motion.fps, n, e_used)
        return choose_per_body([r for r, h in zip(runs_, at_hold) if not h] + kept, owner)

    def covering(runs_):
        cov = np.zeros((T, len(bodies)), bool)
        for r in runs_:
            cov[r.first:r.last + 1, r.body if isinstance(r, _Held) else int(owner[r.candidate])] = True
        return cov

    held = covering(pos_runs)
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

    hold = max(n, int(round(min_hold * motion.fps)))
    low = _lowest(R, p, samples)
    lows = [float(np.median(low[c.first:c.last + 1, parts.index(c.body)])) for c in contacts]
    keyed_ids = {id(k.contact) for k in keyed}
    # a keyed hold is where the keys put it (the sketch moves it in between)
    heights = [float(c.world_point[1]) if id(c) in keyed_ids else
               _held_height(c, R, p, samples[parts.index(c.body)], parts.index(c.body), e_used, lo)
               for c, lo in zip(contacts, lows)]
    if ground == "auto":
        floor = _contact_floor(contacts, heights, bodies, floor)
    contacts = [_with_support(c, bodies, floor, h, support_tol, hold, R, p, parts.index(c.body), com_y)
                for c, h in zip(contacts, heights)]
    contacts = _standing_arms_raised(_on_raised_surfaces(contacts, heights, bodies, floor, support_tol), bodies, T)
    contacts.sort(key=lambda c: (c.first, c.body))
    stages = _stages(contacts, bodies, T)
    if any(s.kind == "flight" for s in stages):
        stages = [replace(s, fall=fitted_fall(com_y, motion.fps, s.first, s.last)) if s.kind == "flight" else s
                  for s in stages]
    params = {"parts": parts, "n": int(n), "e": float(e), "e_used": e_used, "ground": floor,
              "support_tol": support_tol, "min_hold": min_hold, "smooth": smooth, "noise_tol": noise_tol, "jitter_m": jitter}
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


def _positional_contacts(run, body, R, p, samples, extent, e, n_min) -> list[Contact]:
    """The contacts of a positional run (none when no point of the body stays still).

    The least-squares set is used when it touches the body (within e). Otherwise, as with noisy
    motion capture where the best-fitting pivot of a nearly still foot drifts off the foot, the
    body's own surface samples that stay within e of their place decide, and the run is split
    where none of them does (see :func:`_still_samples_contact`)."""
    Rs, ps = R[run.first, run.body], p[run.first, run.body]
    to_local = lambda x: Rs.T @ (x - ps)  # noqa: E731
    if run.dim == 3:
        return [_plane_at_lowest(run, body, Rs, ps, samples)]
    axes_local = Rs.T @ run.axes if run.dim else np.zeros((3, 0))
    dist, on = set_distance(body, to_local(run.point), axes_local, extent)
    if dist <= e:
        world_on = Rs @ on + ps
        if run.dim == 0:
            return [Contact(body.name, "positional", "point", run.first, run.last, _t(on), None, _t(world_on),
                            None, run.residual)]
        axis = run.axes[:, 0] if run.dim == 1 else run.normal
        return [Contact(body.name, "positional", "line" if run.dim == 1 else "plane", run.first, run.last,
                        _t(on), _t(Rs.T @ axis), _t(world_on), _t(axis), run.residual)]
    # fall back on the body's own points that stay still: split the run where none does
    frames = slice(run.first, run.last + 1)
    world = np.einsum("tij,pj->tpi", R[frames, run.body], samples) + p[frames, run.body, None]
    out, s, F = [], 0, len(world)
    while s < F - 1:
        drift = np.maximum.accumulate(np.linalg.norm(world[s:] - world[s], axis=-1), axis=0)  # (F-s, K)
        over = np.flatnonzero(drift.min(axis=1) > e)     # no sample still from s up to here
        stop = over[0] if len(over) else F - s                        # frames s .. s+stop-1 hold
        if stop >= n_min:
            still = drift[:stop].max(axis=0) <= e
            out.append(_still_samples_contact(body, run.first + s, run.first + s + stop - 1, samples[still],
                                              float(drift[:stop, still].max()), R[run.first + s, run.body],
                                              p[run.first + s, run.body], e))
        s += max(stop, 1)
    return out


def _still_samples_contact(body, first, last, pts, res, Rs, ps, e) -> Contact:
    """Three or more spread-out still points make a plane (the lowest, facing up), two or more a
    line, one a point."""
    spread = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False) if len(pts) > 1 else np.zeros(3)
    if len(pts) >= 3 and spread[1] > e:
        world = pts @ Rs.T + ps
        low = world[np.argmin(world[:, 1])]
        return Contact(body.name, "positional", "plane", first, last, _t(Rs.T @ (low - ps)), _t(Rs.T @ _UP),
                       _t(low), _t(_UP), res)
    lowest = pts[np.argmin((pts @ Rs.T)[:, 1])]
    if len(pts) >= 2 and spread[0] > e:
        d = np.linalg.svd(pts - pts.mean(axis=0))[2][0]
        return Contact(body.name, "positional", "line", first, last, _t(lowest), _t(d), _t(Rs @ lowest + ps),
                       _t(Rs @ d), res)
    return Contact(body.name, "positional", "point", first, last, _t(lowest), None, _t(Rs @ lowest + ps), None, res)


def _plane_at_lowest(run, body, Rs, ps, samples, residual=None) -> Contact:
    """A still body (or still face): a plane constraint on its lowest face, facing up."""
    world = samples @ Rs.T + ps
    low = world[np.argmin(world[:, 1])]
    return Contact(body.name, "positional", "plane", run.first, run.last, _t(Rs.T @ (low - ps)), _t(Rs.T @ _UP),
                   _t(low), _t(_UP), run.residual if residual is None else residual)


LEVEL = np.cos(np.radians(15.0))   # a raised contact's plane faces up within 15 degrees


def _with_support(c: Contact, bodies, floor, height, tol, hold, R, p, k, com_y) -> Contact:
    """Whether a contact holds the body up, and on what (``surface``: the floor's height, a raised
    surface's, None for a bar grip): within ``tol`` of the floor; or, held ``hold`` frames or
    more above it, a hand above the COM (a grip: a hand still at the side of a standing body is
    not one) or a foot held flat, its sole level (a step: the body frame's y axis up within 15
    degrees, as the zero pose stands on its soles)."""
    if floor is None or height - floor <= tol:
        return replace(c, support=True, surface=float(height if floor is None else floor))
    seg = next(b.segment for b in bodies if b.name == c.body)
    if c.last - c.first + 1 < hold:
        return replace(c, support=False, surface=None)
    if seg == "hand" and c.category == "positional" and _above_com(c, R, p, k, com_y):
        return replace(c, support=True, surface=None)
    if seg in ("foot", "toes") and c.category == "positional" and c.shape == "plane" \
            and np.median(R[c.frames, k, 1, 1]) >= LEVEL:
        return replace(c, support=True, surface=float(height))
    return replace(c, support=False, surface=None)


def _on_raised_surfaces(contacts, heights, bodies, floor, tol) -> list[Contact]:
    """A foot's, toe's or hand's contact at the height of a raised surface that a flat foot
    found (:func:`_with_support`), within ``tol``, rests on it too, however short or tilted (the
    toes rolling off a step, hands planted on a box)."""
    raised = sorted({c.surface for c in contacts if c.support and c.surface is not None and c.surface != floor})
    seg = {b.name: b.segment for b in bodies}
    out = []
    for c, h in zip(contacts, heights):
        near = [r for r in raised if abs(h - r) <= tol]
        if not c.support and near and seg[c.body] in ("foot", "toes", "hand"):
            c = replace(c, support=True, surface=float(min(near, key=lambda r: abs(h - r))))
        out.append(c)
    return out


def _standing_arms_raised(contacts, bodies, T) -> list[Contact]:
    """A hand held above the COM while the feet support for most of its frames grips nothing:
    the arms are raised (a grip needs the body hanging from it)."""
    seg = {b.name: b.segment for b in bodies}
    feet = np.zeros(T, bool)
    for c in contacts:
        if c.support and seg[c.body] in ("foot", "toes"):
            feet[c.first:c.last + 1] = True
    return [replace(c, support=False) if c.support and c.surface is None and seg[c.body] == "hand"
            and feet[c.first:c.last + 1].mean() > 0.5 else c for c in contacts]


def _above_com(c: Contact, R, p, k, com_y) -> bool:
    """Whether a contact's body point is above the COM over most of its frames (a grip the body
    hangs from)."""
    f = slice(c.first, c.last + 1)
    y = (np.einsum("tij,j->ti", R[f, k], np.asarray(c.local_point)) + p[f, k])[:, 1]
    return bool(np.median(y - com_y[f]) > 0)


def _keyed_holds(keys, R, p, centers, extent, bodies, samples, e, n, floor, tol, com_y) -> list["_Held"]:
    """Hands held from one keyframe to a later one (see :func:`detect`'s ``keys``): the
    positional runs of the keyed frames alone, each at least ``n`` frames long, on the floor
    (within ``tol``) or above the COM."""
    T = len(p)
    keys = sorted({int(k) for k in keys if 0 <= int(k) < T})
    hands = [k for k, b in enumerate(bodies) if b.segment == "hand"]
    if len(keys) < 2 or not hands:
        return []
    # key pair by key pair: any turn in a plane between two keys holds some line still, so a
    # run over all the keys would pair each key with the one before and skip the next pair
    held: list[_Held] = []
    for a, b in zip(keys, keys[1:]):
        pair = [a, b]
        for run in positional_runs(R[pair][:, hands], p[pair][:, hands], centers[hands], extent[hands], 2, e):
            run.body = hands[run.body]
            for c in _positional_contacts(run, bodies[run.body], R[pair], p[pair], samples[run.body], extent[run.body],
                                          e, 2):
                c = replace(c, first=a, last=b)
                last = next((h for h in held if h.body == run.body and h.last == a
                             and np.linalg.norm(np.subtract(h.contact.world_point, c.world_point)) <= e), None)
                if last is not None:          # the same hold on from the key before
                    last.last = b
                    last.contact = replace(last.contact, last=b)
                else:
                    held.append(_Held(run.body, a, b, c))
    out = []
    for h in held:
        c = h.contact
        if c.last - c.first + 1 < n:
            continue
        on_floor = floor is not None and abs(float(c.world_point[1]) - floor) <= tol
        if on_floor or _above_com(c, R, p, h.body, com_y):
            out.append(h)
    return out


def _stages(contacts, bodies, T) -> list[Stage]:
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
        elif c.surface is not None:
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


def _held_height(c: Contact, R, p, samples, k: int, e: float, fallback: float) -> float:
    """Height of what a positional contact holds still: the median over its frames of the lowest
    of the body's surface samples that stay within 2e of their first place (the body's lowest
    point stands for a foot whose lowest point is what rests; a pointed foot pausing at the top of
    a small hop keeps a point near the ankle still while its toes, the body's lowest geometry,
    hang within a few cm of the floor). A sliding point's height is its own (on the floor by
    construction); ``fallback`` when no sample stays still."""
    if c.category != "positional":
        return float(c.world_point[1])
    f = slice(c.first, c.last + 1)
    world = np.einsum("tij,pj->tpi", R[f, k], samples) + p[f, k, None]          # (F, K, 3)
    still = np.linalg.norm(world - world[:1], axis=-1).max(axis=0) <= 2.0 * e
    if not still.any():
        return fallback
    return float(np.median(world[:, still, 1].min(axis=1)))


def _lowest(R, p, samples) -> np.ndarray:
    """Height (T, P) of each part's lowest geometry point in every frame."""
    return np.stack([(np.einsum("tij,pj->tpi", R[:, k], s) + p[:, k, None])[..., 1].min(axis=1)
                     for k, s in enumerate(samples)], axis=1)


def _floor(R, p, samples) -> float:
    """First floor estimate: a low percentile of the lowest geometry point over the frames."""
    return float(np.percentile(_lowest(R, p, samples).min(axis=1), 2))


def _contact_floor(contacts, heights, bodies, fallback: float) -> float:
    """Floor height from where the feet rest: the duration-weighted 25th percentile of the foot
    contacts' held heights (:func:`_held_height`). Geometry alone misleads on real rigs: a pointed foot's
    capsule dips below the floor that a flat foot stands on (ballet relevés put the 2nd percentile
    of the lowest point 5-7 cm under the stance height of CMU's Character Creator rigs)."""
    seg = {b.name: b.segment for b in bodies}
    h = np.array([lo for c, lo in zip(contacts, heights) if seg[c.body] in ("foot", "toes")])
    w = np.array([c.last - c.first + 1 for c in contacts if seg[c.body] in ("foot", "toes")], float)
    if not len(h):
        return fallback
    o = np.argsort(h)
    cw = np.cumsum(w[o])
    return float(h[o][np.searchsorted(cw, 0.25 * cw[-1])])


def _jitter(p) -> float:
    """Frame-to-frame noise of the parts (m), measured where they are slowest (the slowest 5% of
    frames, where real motion adds least): the median second difference of their positions
    divided by sqrt(6) (white noise of std s has second differences of std s*sqrt(6)). The
    slowest fifth read a clean 30 fps run as 9 mm of jitter: at that rate a stance foot still
    rolls between most frames (1.8 mm now; with 3 mm of added noise 5.8)."""
    if len(p) < 3:
        return 0.0
    d1 = np.linalg.norm(p[2:] - p[:-2], axis=-1)
    d2 = np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=-1)
    slow = d1 <= np.percentile(d1, 5)
    return float(np.median(d2[slow]) / np.sqrt(6))


def _smooth(R, p, sigma):
    """Gaussian smoothing in time of positions and (sign-continuous) quaternions."""
    ps = gaussian_filter1d(p, sigma, axis=0, mode="nearest")
    q = hemisphere_continuous(matrix_to_quat(R), axis=0)
    qs = gaussian_filter1d(q, sigma, axis=0, mode="nearest")
    qs /= np.linalg.norm(qs, axis=-1, keepdims=True)
    return quat_to_matrix(qs), ps
