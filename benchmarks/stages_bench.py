"""The constrained-stage examples (skating, high bar, handspring) synthesized with the defaults.

Prints one table: frames, stages, status, iterations, solve seconds, the largest constraint
violation, and the between-frames figures of each flight (L's largest relative deviation read by
central differences of the rigid bodies; the C2-interpolated COM's largest distance from the
ballistic path, mm), then what each example's contacts rest on, measured with the kinematics
module on the result: sliding points off their lines, grips off their bar, contacts off their
surface heights (mm). ``--pictures DIR`` also writes each example's sketch-above-result poses
(DIR/<name>.png, the pictures of docs/stages.md)."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

import sketchmotion as sm
from sketchmotion.kinematics import forward_kinematics
from sketchmotion.problem import ContactPoint, SlidingPoint

EXAMPLES = ("skating", "high-bar", "handspring")


def _points(sol, term):
    fk = forward_kinematics(sol.problem.character, torch.tensor(sol.motion.q[list(term.frames)]))
    return np.einsum("tij,j->ti", fk.R[:, term.body].numpy(), term.local) + fk.p[:, term.body].numpy()


def contact_figures(sol) -> dict:
    """mm: the largest distance of sliding points from their lines or planes, of grips from their
    bar, of other contact points from where they were planted (their surface heights included)."""
    out = {"sliding": 0.0, "bar": 0.0, "planted": 0.0}
    bars = sol.detection.environment.bars
    for t in sol.problem.equalities:
        if isinstance(t, SlidingPoint):
            off = (_points(sol, t) - t.origin) @ np.asarray(t.normals).T
            out["sliding"] = max(out["sliding"], 1000 * float(np.abs(off).max()))
        elif isinstance(t, ContactPoint):
            x = _points(sol, t)
            out["planted"] = max(out["planted"], 1000 * float(np.linalg.norm(x - t.world, axis=1).max()))
            for b in bars:
                if b.first <= t.frames[0] <= b.last and t.body in [sol.problem.character.body_index(n) for n in b.bodies]:
                    d = np.asarray(b.direction)
                    r = x - np.asarray(b.point)
                    out["bar"] = max(out["bar"], 1000 * float(np.linalg.norm(r - np.outer(r @ d, d), axis=1).max()))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pictures", type=Path, help="write DIR/<example>.png: the sketch above the result")
    ap.add_argument("--only", nargs="+", choices=EXAMPLES, help="these examples")
    args = ap.parse_args(argv)
    print(f"{'example':<11} {'frames':>6}  {'stages':<44} {'status':<10} {'iters':>5} {'solve s':>7} {'max viol':>9}  "
          f"flights: L rel dev, COM off path (mm)")
    surfaces = []
    for name in args.only or EXAMPLES:
        t = time.perf_counter()
        sol = sm.synthesize(name, progress=False)
        seconds = time.perf_counter() - t
        r = sol.report
        stages = " ".join(f"{k}{b - a + 1}" for k, a, b in sol.problem.stages)
        viol = max(r.violations.values()) if r.violations else 0.0
        flights = sol.quality()["between_frames"]["flights"]
        fl = ", ".join(f"{f['angular_momentum_relative']:.0e} {1000 * f['smooth_com_off_path']:.2f}" for f in flights)
        print(f"{name:<11} {sol.problem.n_frames:6d}  {stages:<44} {r.status:<10} {r.iterations:5d} {seconds:7.1f} "
              f"{viol:9.1e}  {fl}")
        env = sol.detection.environment
        surfaces.append((name, contact_figures(sol), [round(p.height, 3) for p in env.planes], len(env.bars)))
        if args.pictures:
            args.pictures.mkdir(parents=True, exist_ok=True)
            sol.poses_figure().savefig(args.pictures / f"{name}.png", dpi=60)
        sys.stdout.flush()
    print()
    print(f"{'example':<11} {'planes at (m)':<16} {'bars':>4} {'sliding off (mm)':>17} {'grip off bar (mm)':>18} "
          f"{'planted off (mm)':>17}")
    for name, c, planes, bars in surfaces:
        print(f"{name:<11} {str(planes):<16} {bars:4d} {c['sliding']:17.4f} {c['bar']:18.4f} {c['planted']:17.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
