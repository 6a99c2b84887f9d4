"""Kinematics and BVH benchmarks: prints a table (no assertions; see tests for correctness).

FK + COM + angular momentum + backward pass of the 51-DOF human over T frames, and loading the
2,752-frame CMU clip.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from sketchmotion.character import preset
from sketchmotion.io.bvh import load_bvh
from sketchmotion.kinematics import motion_momentum

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"


def best_of(fn, repeat=30, warmup=5):
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * float(np.median(ts)), 1e3 * float(np.min(ts))


def kinematics_rows():
    ch = preset("adult-male")
    rng = np.random.default_rng(0)
    rows = []
    for T in (100, 1000, 4000):
        q0 = torch.tensor(np.tile(ch.default_q(), (T, 1)) + rng.normal(scale=0.3, size=(T, ch.n_dofs)))

        def fwd():
            with torch.no_grad():
                m = motion_momentum(ch, q0, 30.0)
                return m.com.sum() + m.angular.sum()

        def fwd_bwd():
            q = q0.clone().requires_grad_(True)
            m = motion_momentum(ch, q, 30.0)
            (m.com.square().sum() + m.angular.square().sum()).backward()

        f_med, _ = best_of(fwd)
        fb_med, fb_min = best_of(fwd_bwd, repeat={100: 200, 1000: 40}.get(T, 8), warmup=10)
        rows.append((T, f_med, fb_med, fb_min, fb_med / T * 1e3))
    return rows


def main():
    import os
    torch.set_num_threads(int(os.environ.get("BENCH_THREADS", torch.get_num_threads())))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, float64")
    print()
    print("FK + COM + angular momentum (51-DOF adult-male), median of repeats")
    print(f"{'frames':>7} | {'forward ms':>10} | {'fwd+bwd ms':>10} | {'best fwd+bwd':>12} | {'us/frame':>8}")
    print("-" * 60)
    for T, f, fb, fbmin, per in kinematics_rows():
        print(f"{T:7d} | {f:10.2f} | {fb:10.2f} | {fbmin:12.2f} | {per:8.2f}")
    print()
    clip = MOCAP / "cmu_01_01_forward_jumps.bvh"
    if clip.exists():
        med, best = best_of(lambda: load_bvh(clip), repeat=5, warmup=1)
        imp = load_bvh(clip)
        print(f"BVH load {clip.name}: {imp.motion.n_frames} frames, {imp.character.n_bodies} joints: "
              f"median {med:.0f} ms, best {best:.0f} ms")
    else:
        print(f"BVH load: skipped ({clip} not found)")


if __name__ == "__main__":
    main()
