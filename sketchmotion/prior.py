"""The seed database of the pose prior, built from motion capture (paper, section 5.1).

Transitions of real clips (DeepMimic clips shipped by pybullet, any folder of BVH files) become
:class:`pose_prior.Example`s: their features and mass points (:mod:`sketchmotion.transitions`)
and, as pose payload, the takeoff and landing DOF vectors of the clip's character.
"""
from __future__ import annotations

import os
from pathlib import Path

from pose_prior import Example, PosePrior, PoseStore, StoreUnavailable, default_path

from .detect import detect
from .motion import Motion
from .transitions import known_default_mass_points, transitions

DEEPMIMIC = "deepmimic"
# bumped whenever detection or the transition features change what a clip yields; default_prior
# rebuilds the DeepMimic examples of a store seeded by another version (user examples stay)
SEED_VERSION = 4


def examples_from_motion(motion: Motion, source: str = "mocap", label: str = "") -> list[Example]:
    """One example per transition (flight between two constrained stages) of the motion."""
    det = detect(motion)
    meta = {"clip": motion.name, "fps": motion.fps, "seed_version": SEED_VERSION}
    default = known_default_mass_points(motion.character)      # a BVH rig's zero pose need not stand
    if default is not None:
        meta["default_mass_points"] = default.tolist()
    out = []
    for tr in transitions(motion, det):
        out.append(Example(tr.features, tr.mass_points, source, label or motion.name, motion.character.name,
                           motion.q[tr.takeoff], motion.q[tr.landing],
                           {**meta, "takeoff_frame": tr.takeoff, "landing_frame": tr.landing}))
    return out


def _motions(spec: str):
    """Motions named by a build source: 'deepmimic', a BVH file, or a folder of BVH files."""
    if spec == DEEPMIMIC:
        from .io.deepmimic import clip_paths, load_deepmimic
        for name, p in clip_paths().items():
            yield f"deepmimic:{name}", load_deepmimic(p)
        return
    p = Path(spec)
    files = sorted(p.glob("*.bvh")) if p.is_dir() else [p]
    if not files or not all(f.suffix.lower() == ".bvh" and f.exists() for f in files):
        raise FileNotFoundError(f"{spec!r} is neither 'deepmimic', a .bvh file nor a folder of .bvh files")
    from .io.bvh import load_bvh
    for f in files:
        m = load_bvh(f).motion
        if f.name.startswith("cmu_01_01"):       # the cgspeed conversion's added T-pose frame
            m = m.frames(1, m.n_frames)
        yield f.stem, m


def build_seed(sources: list[str], store: PoseStore, progress: bool = True) -> dict[str, int]:
    """Add the transitions of every clip named by ``sources``; returns examples per clip.
    Each clip's examples go in in one transaction."""
    from tqdm.auto import tqdm

    counts: dict[str, int] = {}
    items = [(name, m) for s in sources for name, m in _motions(s)]
    for name, exs in _clip_examples(tqdm(items, desc="seed", unit="clip", disable=not progress)):
        store.add_many(exs)
        counts[name] = len(exs)
    return counts


def _clip_examples(motions):
    """(clip name, its examples) for (name, motion) pairs, as the seed stores them."""
    for name, m in motions:
        yield name, examples_from_motion(m, "mocap", name)


_FALLBACK: Path | None = None     # this process's temporary store, when the user data dir cannot hold one


def default_prior(path: str | os.PathLike | None = None) -> PosePrior:
    """The prior at ``path`` (default: the user data dir), seeded from the DeepMimic clips on
    first use, and reseeded (the DeepMimic examples only, in one transaction) when they come from
    another :data:`SEED_VERSION`. Where the user data dir cannot hold a store (a read-only home on
    a classroom machine) the default is a temporary one for this process, with a warning: accepted
    poses then last until it ends. A damaged or foreign file there is an error, never replaced."""
    global _FALLBACK
    if path is None and _FALLBACK is not None:
        path = _FALLBACK
    try:
        store = PoseStore(path or default_path())
    except StoreUnavailable as e:
        if path is not None:
            raise
        import atexit
        import shutil
        import tempfile
        import warnings
        folder = tempfile.mkdtemp(prefix="sketchmotion-prior-")
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        _FALLBACK = Path(folder) / "pose_prior.sqlite"
        warnings.warn(f"{e}; using a temporary pose store for this session ({_FALLBACK}): poses accepted "
                      "into it will not persist (pass a store path to keep them)", stacklevel=2)
        store = PoseStore(_FALLBACK)
    if len(store) == 0:
        build_seed([DEEPMIMIC], store, progress=False)
    else:
        stale = [e.id for e in store.examples() if e.source == "mocap" and e.label.startswith(f"{DEEPMIMIC}:")
                 and e.meta.get("seed_version") != SEED_VERSION]
        if stale:
            fresh = [ex for _, exs in _clip_examples(_motions(DEEPMIMIC)) for ex in exs]
            store.replace_many(stale, fresh)
    return PosePrior(store)


def own_prior(path: str | os.PathLike) -> PosePrior:
    """A pose store of one's own at ``path`` (a notebook's, a student's on a shared account):
    poses accepted into it reach no other store. Created on first use with the seed examples
    only, copied from the user's default store (seeded from the DeepMimic clips on its own first
    use), never the poses others accepted there; built beside ``path`` and renamed into place, so
    an interrupted copy leaves no half-seeded store."""
    path = Path(path)
    if not path.exists():
        seed = [e for e in default_prior().store.examples() if e.source == "mocap"]
        tmp = path.with_name(path.name + ".tmp")
        tmp.unlink(missing_ok=True)
        with PoseStore(tmp) as st:
            st.add_many(seed)
        os.replace(tmp, path)
    return default_prior(path)
