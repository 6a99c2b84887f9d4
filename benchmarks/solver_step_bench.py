"""What one step of the torch solver costs, by part, at 1x, 4x and 16x the broad jump's length
(the problems of synthesis_bench.py's jumps(), started from the crouched sketch; 16x with
BENCH_16X=1).

Prints, per length: frames, unknowns, rows (coupled / all), and the best of three timings (ms)
of the Jacobian, the Gauss-Newton matrix, J^T v, and one factorization of the damped system (the
band and Schur complement, or the sparse LDL when the parameters outnumber 1.5 band widths),
with numpy's BLAS at one thread as in the solve. Per frame the parts should stay about flat.
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from synthesis_bench import jumps  # noqa: E402

from sketchmotion.detect import detect  # noqa: E402
from sketchmotion.problem import build_problem  # noqa: E402
from sketchmotion.problem.initial import crouch_start  # noqa: E402
from sketchmotion.solve.linear import BandedSystem, SparseLDL, single_blas_thread  # noqa: E402
from sketchmotion.solve.residuals import Residuals  # noqa: E402
from sketchmotion.synthesis import resolve_sketch  # noqa: E402


def best(f, k=3):
    ts = []
    for _ in range(k):
        t = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t)
    return 1e3 * min(ts), out


def main():
    sizes = (1, 4) + ((16,) if os.environ.get("BENCH_16X") else ())
    print(f"{'length':>6} {'frames':>6} {'unknowns':>8} {'rows':>15} {'jacobian':>9} {'gauss-newton':>12} "
          f"{'J^T v':>6} {'factor':>7} {'(kind)':>6} {'jacobian/frame':>15}")
    with single_blas_thread():
        for n in sizes:
            sk = jumps(n) if n > 1 else resolve_sketch("broad-jump")
            det = detect(sk.interpolate(), parts=list(sk.parts) or None, ground=0.0)
            pb = build_problem(sk, det)
            R = Residuals(pb)
            z = R.space.start(R.join(*pb.start_point(crouch_start(pb), None)).numpy())
            tj, lin = best(lambda: R.jacobian(z))
            w = np.ones(R.m)
            tg, H = best(lambda: lin.gauss_newton(w))
            tr, _ = best(lambda: lin.rmatvec(w))
            system = BandedSystem(H, R.space.frame, SparseLDL())
            damping = 1e-3 * np.maximum(H.diagonal(), 1e-12)
            none = np.zeros(R.space.Nt, bool)
            system.factor(damping, none)                     # the LDL's symbolic analysis, once a solve
            tf, _ = best(lambda: system.factor(damping, none))
            kind = "LDL" if system.ldl is not None else "band"
            print(f"{n:>5}x {pb.n_frames:6d} {R.space.Nt:8d} {R.mc:7d} / {R.m:6d} {tj:9.1f} {tg:12.1f} {tr:6.1f} "
                  f"{tf:7.1f} {kind:>6} {tj / pb.n_frames:15.2f}")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
