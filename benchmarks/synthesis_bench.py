"""Synthesis benchmarks (torch solver): every example, a warm-started re-solve after changing one
keyframe, and the growth with motion length (1x, 2x, 4x the broad jump as a sequence of jumps;
16x with BENCH_16X=1).

Prints one table; targets: broad jump < 10 s, warm re-solve < 2 s, time ~ linear in
frames. Seconds are the best of three runs (16x: one), since this machine's speed drifts by tens
of percent within minutes; the spread is printed beside. The physical measures come from the
kinematics module (Solution.quality)."""
from __future__ import annotations

import os
import sys
import time

import sketchmotion as sm
from sketchmotion.examples import example_names
from sketchmotion.motion import Keyframe, Sketch
from sketchmotion.synthesis import resolve_sketch

PRIOR = None if os.environ.get("BENCH_NO_PRIOR") else "default"


def jumps(n: int) -> Sketch:
    """n broad jumps in a row: each the example's takeoff / peak / landing keys, 35 frames apart."""
    bj = resolve_sketch("broad-jump")
    keys = []
    for j in range(n):
        for k in bj.keyframes:
            v = dict(k.values)
            v["pelvis:tz"] = v["pelvis:tz"] + 1.2 * j
            keys.append(Keyframe(k.frame + 35 * j, v))
    return Sketch(bj.character, bj.n_frames + 35 * (n - 1), bj.fps, tuple(keys), f"{n}x broad jump", bj.parts)


def timed(run, repeats: int = 3):
    """(the last solution, the seconds of each run) of ``run()`` repeated."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        sol = run()
        times.append(time.perf_counter() - t)
    return sol, times


def row(name, sol, times):
    r, pb = sol.report, sol.problem
    q = sol.quality()
    viol = max(r.violations.values()) if r.violations else 0.0
    rows = r.rows.get("equality_rows", 0) + r.rows.get("inequality_rows", 0)
    spread = f"{min(times):.2f}-{max(times):.2f}" if len(times) > 1 else ""
    print(f"{name:<22} {pb.n_frames:6d} {pb.q_sketch.shape[1]:5d} {pb.n_variables:7d} {rows:7d} {r.iterations:5d} "
          f"{min(times):8.2f} {spread:>10} {viol:10.2e} {q['flight_com_acceleration_error']:9.1e} {r.status}")
    sys.stdout.flush()


def main():
    # the prior's scikit-learn import (about 1 s, once per process) is timed apart, so that the
    # first example's row is comparable with the others
    t = time.perf_counter()
    import sklearn.neighbors  # noqa: F401
    t_import = time.perf_counter() - t
    # so is the first synthesis of a process (torch's first vmapped products and the lazy
    # imports: about a second more than the same solve again)
    t = time.perf_counter()
    sm.synthesize("broad-jump", prior=PRIOR, progress=False)
    t_first = time.perf_counter() - t
    print(f"torch {__import__('torch').__version__}, {os.cpu_count()} cores; times include detection, "
          f"transition poses (prior + IK) and the solve; importing scikit-learn first took {t_import:.1f} s, "
          f"the process's first synthesis (the broad jump, not in the table) {t_first:.1f} s")
    print(f"{'example':<22} {'frames':>6} {'dofs':>5} {'vars':>7} {'constr':>7} {'iters':>5} {'seconds':>8} "
          f"{'(3 runs)':>10} {'max viol':>10} {'acc err':>9} status")
    first = None
    for name in example_names():
        sol, times = timed(lambda: sm.synthesize(name, prior=PRIOR, progress=False))
        row(name, sol, times)
        if name == "broad-jump":
            first = sol
    # warm start: the peak keyframe 3 cm higher, from the previous solution
    bj = resolve_sketch("broad-jump")
    keys = list(bj.keyframes)
    v = dict(keys[1].values)
    v["pelvis:ty"] += 0.03
    keys[1] = Keyframe(keys[1].frame, v)
    changed = Sketch(bj.character, bj.n_frames, bj.fps, tuple(keys), bj.name, bj.parts)
    sol, times = timed(lambda: sm.synthesize(changed, prior=PRIOR, progress=False, warm_start=first))
    row("broad-jump warm +3cm", sol, times)
    for n in (2, 4) + ((16,) if os.environ.get("BENCH_16X") else ()):   # 16x: about 40 s
        sol, times = timed(lambda: sm.synthesize(jumps(n), prior=PRIOR, progress=False), 1 if n == 16 else 3)
        row(f"{n}x broad jump", sol, times)


if __name__ == "__main__":
    main()
