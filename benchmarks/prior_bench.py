"""Pose-prior benchmarks: suggest() on a 10,000-example store, building the seed database, and
leave-one-out mass-point error of the KNN against the database-mean baseline."""
from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pose_prior import BOUNDS, Example, PosePrior, PoseStore

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"


def main():
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as d:
        st = PoseStore(Path(d) / "big.sqlite")
        lo, hi = BOUNDS[:, 0], BOUNDS[:, 1]
        X = lo + rng.random((10_000, 11)) * (hi - lo)
        t = time.perf_counter()
        st.add_many([Example(x, rng.normal(size=(2, 3, 3)), "mocap") for x in X])
        t_add = time.perf_counter() - t
        t = time.perf_counter()
        pr = PosePrior(st)
        t_load = time.perf_counter() - t
        ts = []
        for i in range(500):
            q = X[i] + rng.normal(scale=0.02, size=11)
            t = time.perf_counter()
            pr.suggest(q, k=3)
            ts.append(time.perf_counter() - t)
        print("pose prior, 10,000 examples")
        print(f"  add_many (one transaction): {t_add * 1e3:8.1f} ms")
        print(f"  load + index:               {t_load * 1e3:8.1f} ms")
        print(f"  suggest k=3: median {np.median(ts) * 1e3:.2f} ms, 95th percentile {np.percentile(ts, 95) * 1e3:.2f} ms")
        st.close()

        try:
            from sketchmotion.prior import DEEPMIMIC, build_seed
        except ImportError as e:          # pragma: no cover
            print(f"seed: skipped ({e})")
            return
        sources = [DEEPMIMIC] + ([str(MOCAP)] if MOCAP.is_dir() else [])
        seed = PoseStore(Path(d) / "seed.sqlite")
        t = time.perf_counter()
        counts = build_seed(sources, seed, progress=False)
        t_seed = time.perf_counter() - t
        dm = sum(v for k, v in counts.items() if k.startswith("deepmimic:"))
        print()
        print(f"seed database from {', '.join(sources)}: {sum(counts.values())} transitions "
              f"({dm} from the DeepMimic clips) from {len(counts)} clips in {t_seed:.1f} s")
        prior = PosePrior(seed)
        _, _, Y = seed.arrays_since(0)
        knn = prior.leave_one_out(3)
        n = len(Y)
        mean = [np.linalg.norm((Y.sum(0) - Y[i]) / (n - 1) - Y[i], axis=-1).mean() for i in range(n)]
        print(f"leave-one-out mean mass-point error: KNN (k=3) {100 * knn.mean():.1f} cm, "
              f"database mean {100 * np.mean(mean):.1f} cm  (n = {n})")
        seed.close()


if __name__ == "__main__":
    sys.exit(main())
