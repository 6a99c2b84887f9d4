"""The K-nearest-neighbour transition-pose estimator (paper, section 5.1).

Examples are compared on their scaled features (:func:`pose_prior.features.scale`); the k most
similar ones (k = 3 by default) are interpolated with weights proportional to their similarity,
Shepard's inverse-distance weights with the usual power 2 (:func:`similarity_weights`). The
index grows incrementally: new examples go to a small buffer searched by brute force next to
the k-d tree of the rest, which is rebuilt only when the buffer passes a fraction of the tree's
size.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.neighbors import NearestNeighbors

from .features import N_FEATURES, OUTPUT_SHAPE, feature_vector, scale
from .scaling import rescale
from .store import Example, PoseStore

_REBUILD_FRACTION = 0.1
_EPS = 1e-9
# Shepard's power: with 1 a neighbour 1.6x as far still got 0.6x the nearest's weight, and the
# seed's one standing jump (DeepMimic's) was outvoted by two spin hops for the broad jump, whose
# targets then asked for a trunk folded past the spine's range
POWER = 2


def similarity_weights(d: np.ndarray) -> np.ndarray:
    """Normalized weights (..., k) of neighbours at scaled-feature distances d (..., k; inf: none)."""
    w = np.where(np.isfinite(d), 1.0 / (np.asarray(d) + _EPS) ** POWER, 0.0)
    return w / w.sum(axis=-1, keepdims=True)


@dataclass(frozen=True)
class Suggestion:
    """Interpolated mass points (2, 3, 3) and the neighbours used (ids, distances, weights), plus
    the nearest neighbour's pose payload when it has one (skeleton id, takeoff and landing DOFs)."""

    mass_points: np.ndarray
    neighbours: tuple[int, ...]
    distances: np.ndarray
    weights: np.ndarray
    skeleton: str | None = None
    takeoff_pose: np.ndarray | None = None
    landing_pose: np.ndarray | None = None


class PosePrior:
    """KNN over a :class:`PoseStore` (or over in-memory arrays with ``store=None``)."""

    def __init__(self, store: PoseStore | None = None):
        self.store = store
        self._ids = np.zeros(0, int)
        self._x = np.zeros((0, N_FEATURES))
        self._y = np.zeros((0,) + OUTPUT_SHAPE)
        self._defaults = np.zeros((0, 3, 3))      # each example's skeleton default mass points (nan: unknown)
        self._tree: NearestNeighbors | None = None
        self._n_tree = 0
        self._next_local = -1
        if store is not None:
            self.refresh()

    def __len__(self) -> int:
        return len(self._ids)

    def refresh(self) -> int:
        """Pick up examples added to the store since the last refresh; returns how many."""
        if self.store is None:
            return 0
        last = int(self._ids.max()) if len(self._ids) and self._ids.max() > 0 else 0
        ids, x, y = self.store.arrays_since(last)
        self._append(ids, x, y, self.store.defaults_since(last))
        return len(ids)

    def add_arrays(self, features: np.ndarray, mass_points: np.ndarray, defaults: np.ndarray | None = None) -> None:
        """Add in-memory examples (not stored): features (m, 11), mass points (m, 2, 3, 3), and
        optionally their skeletons' default-pose mass points (m, 3, 3)."""
        x = np.atleast_2d(np.asarray(features, float))
        y = np.asarray(mass_points, float).reshape((-1,) + OUTPUT_SHAPE)
        ids = np.arange(self._next_local, self._next_local - len(x), -1)
        self._next_local -= len(x)
        self._append(ids, x, y, None if defaults is None else np.asarray(defaults, float).reshape(-1, 3, 3))

    def add(self, example: Example) -> int:
        """Store an example (one transaction) and index it."""
        if self.store is None:
            raise RuntimeError("this prior has no store; use add_arrays")
        i = self.store.add(example)
        self.refresh()
        return i

    def remove(self, example_id: int) -> None:
        """Delete an example from the store and the index (an undone Accept); KeyError for an id
        the index does not hold."""
        k = np.flatnonzero(self._ids == int(example_id))
        if not len(k):
            raise KeyError(f"no example {example_id} in this prior")
        if self.store is not None and example_id > 0:
            self.store.replace_many([int(example_id)], [])
        keep = self._ids != int(example_id)
        self._ids, self._x, self._y, self._defaults = self._ids[keep], self._x[keep], self._y[keep], self._defaults[keep]
        self._tree = NearestNeighbors(algorithm="kd_tree").fit(self._x) if len(self._ids) else None
        self._n_tree = len(self._ids)

    def _append(self, ids, x, y, defaults=None) -> None:
        if not len(ids):
            return
        if defaults is None:
            defaults = np.full((len(ids), 3, 3), np.nan)
        self._defaults = np.concatenate([self._defaults, defaults])
        self._ids = np.concatenate([self._ids, ids])
        self._x = np.concatenate([self._x, scale(x)])
        self._y = np.concatenate([self._y, y])
        if self._tree is None or len(self._ids) - self._n_tree > _REBUILD_FRACTION * max(self._n_tree, 50):
            self._tree = NearestNeighbors(algorithm="kd_tree").fit(self._x)
            self._n_tree = len(self._ids)

    def suggest(self, features, k: int = 3, default: np.ndarray | None = None) -> Suggestion:
        """The similarity-weighted mean of the k nearest examples' mass points. With ``default``
        (3, 3), the default-pose mass points of the target skeleton, each neighbour learned on a
        skeleton with known default mass points is first rescaled to it (equation 7)."""
        if not len(self._ids):
            raise LookupError("the pose prior is empty: build or import a seed database first")
        q = scale(feature_vector(features))[None]
        k = max(1, min(int(k), len(self._ids)))
        d_t, i_t = self._tree.kneighbors(q, n_neighbors=min(k, self._n_tree))
        cand_i, cand_d = list(i_t[0]), list(d_t[0])
        if len(self._ids) > self._n_tree:                       # the buffer of recent additions
            extra = np.arange(self._n_tree, len(self._ids))
            cand_i += list(extra)
            cand_d += list(np.linalg.norm(self._x[extra] - q, axis=1))
        order = np.argsort(cand_d, kind="stable")[:k]
        idx = np.array(cand_i)[order]
        dist = np.array(cand_d)[order]
        w = similarity_weights(dist)
        ys = self._y[idx]
        if default is not None:
            ys = np.array([y if np.isnan(d).any() else rescale(y, d, default) for y, d in zip(ys, self._defaults[idx])])
        mp = np.einsum("k,kpij->pij", w, ys)
        nearest = int(self._ids[idx[0]])
        skeleton = take = land = None
        if self.store is not None and nearest > 0:
            ex = self.store.get(nearest)
            skeleton, take, land = ex.skeleton, ex.takeoff_pose, ex.landing_pose
        return Suggestion(mp, tuple(int(i) for i in self._ids[idx]), dist, w, skeleton, take, land)

    def leave_one_out(self, k: int = 3, groups=None) -> dict[str, np.ndarray]:
        """Mass-point error (m, mean over the six points) of each example predicted from the others:
        ``knn`` (k nearest, as :meth:`suggest`), and the two baselines ``database_mean`` (the mean
        of the other examples) and ``sketch_pose`` (the skeleton's default standing pose for both
        the takeoff and the landing, i.e. a sketch that keys only the root; nan where the
        example's default is unknown). With ``groups`` (one label per example, e.g. the clip), the
        examples sharing the held-out one's label are left out too (leave-one-clip-out)."""
        n = len(self._x)
        if n < 2:
            raise LookupError(f"leave-one-out needs at least 2 examples, the prior has {n}")
        g = np.arange(n) if groups is None else np.asarray(groups)
        if len(g) != n:
            raise ValueError(f"groups has {len(g)} labels for {n} examples")
        kk = min(k, n - 1)
        i = np.zeros((n, kk), int)
        d = np.zeros((n, kk))
        mean = np.zeros_like(self._y)
        total, count = self._y.sum(axis=0), np.zeros(n)
        for a in range(0, n, 1024):                      # blocks of rows: memory O(1024 n), not O(n^2)
            r = slice(a, min(a + 1024, n))
            same = g[r, None] == g[None, :]
            D = np.where(same, np.inf, np.linalg.norm(self._x[r, None] - self._x[None], axis=-1))
            i[r] = np.argsort(D, axis=1, kind="stable")[:, :kk]
            d[r] = np.take_along_axis(D, i[r], axis=1)
            count[r] = (~same).sum(axis=1)
            mean[r] = total - np.einsum("rn,npij->rpij", same.astype(float), self._y)
        if (count == 0).any():
            raise ValueError("a group holds the whole database: nothing left to predict it from")
        mean /= count[:, None, None, None]
        w = similarity_weights(d)
        err = lambda pred: np.linalg.norm(pred - self._y, axis=-1).mean(axis=(1, 2))  # noqa: E731
        sketch = np.broadcast_to(self._defaults[:, None], self._y.shape)
        return {"knn": err(np.einsum("nk,nkpij->npij", w, self._y[i])), "database_mean": err(mean),
                "sketch_pose": err(sketch)}
