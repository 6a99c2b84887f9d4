"""Pose-prior benchmarks: suggest() on a 10,000-example store, building the seed database, and
leave-one-out mass-point error of the KNN against the database-mean and sketch-pose baselines."""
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
        print()
        print("leave-one-out mean mass-point error (cm, mean over the six mass points), k = 3")
        print(f"{'seed':<28} {'held out':<10} {'n':>4} {'KNN':>6} {'db mean':>8} {'sketch pose':>12} {'(n sketch)':>10}")
        seeds = {"deepmimic (default)": [DEEPMIMIC]}
        if MOCAP.is_dir():
            seeds["deepmimic + shared mocap"] = [DEEPMIMIC, str(MOCAP)]
        for title, sources in seeds.items():
            seed = PoseStore(Path(d) / f"seed{len(sources)}.sqlite")
            t = time.perf_counter()
            counts = build_seed(sources, seed, progress=False)
            t_seed = time.perf_counter() - t
            prior = PosePrior(seed)
            labels = [e.label for e in seed.examples()]
            for held, groups in (("example", None), ("clip", labels)):
                r = prior.leave_one_out(3, groups)
                has = ~np.isnan(r["sketch_pose"])
                print(f"{title:<28} {held:<10} {len(labels):4d} {100 * r['knn'].mean():6.1f} "
                      f"{100 * r['database_mean'].mean():8.1f} {100 * r['sketch_pose'][has].mean():12.1f} {has.sum():10d}")
                if has.sum() < len(labels):
                    print(f"{'':<28} {'  (subset)':<10} {has.sum():4d} {100 * r['knn'][has].mean():6.1f} "
                          f"{100 * r['database_mean'][has].mean():8.1f}")
            print(f"  built from {', '.join(sources)}: {sum(counts.values())} transitions from {len(counts)} clips "
                  f"in {t_seed:.1f} s")
            seed.close()
        print("sketch pose: the skeleton's standing zero pose at takeoff and landing (a sketch that keys only the")
        print("root, like the broad jump); known for the DeepMimic character, not for BVH rigs (their zero pose is")
        print("a T-pose or lies on its side). 'clip': examples of the held-out one's clip are left out too.")


if __name__ == "__main__":
    sys.exit(main())
