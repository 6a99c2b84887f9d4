"""Cleaning real clips: every clip in ../shared/mocap made physical (sketchmotion.capture.clean:
the capture is the sketch, its contacts held, its free-fall flights exact), with the physics
before and after read independently of the solver (contact skate and sinking, the flights' COM
between frames off its ballistic path and its fitted fall) and how far the joints moved.

    .venv/bin/python benchmarks/clean_bench.py [--only CLIP ...] [--fps 30]
"""
from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import numpy as np

from sketchmotion.capture.clean import clean_clip
from sketchmotion.errors import SketchmotionError
from sketchmotion.io.bvh import load_bvh

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"
HEAD = (f"{'clip':<44} {'frames':>6} {'solves':>6} {'s':>6} {'skate mm':>13} {'below mm':>11} "
        f"{'flight COM off mm':>17} {'falls m/s^2 (before)':>21} {'after':>13} {'joints RMS/max cm':>17}  statuses")


def _falls(x) -> str:
    x = [v for v in x if v is not None]
    return f"{min(x):.2f}..{max(x):.2f}" if x else "-"


def line(name: str, r, seconds: float) -> str:
    b, a = r.report["before"], r.report["after"]
    j = r.report["joints"].values()
    rms = float(np.sqrt(np.mean([v["rms_cm"] ** 2 for v in j])))
    worst = max(v["max_cm"] for v in j)
    return (f"{name:<44} {r.motion.n_frames:6d} {len(r.statuses):6d} {seconds:6.1f} "
            f"{b['skate_m'] * 1e3:6.1f}/{a['skate_m'] * 1e3:<6.2f} {b['below_m'] * 1e3:5.1f}/{a['below_m'] * 1e3:<5.2f} "
            f"{b['flight_com_off_path_m'] * 1e3:8.1f}/{a['flight_com_off_path_m'] * 1e3:<8.2f} "
            f"{_falls(b['flight_falls']):>21} {_falls(a['flight_falls']):>13} {rms:8.2f}/{worst:<8.1f}  "
            + ", ".join(f"{n} {s}" for s, n in Counter(r.statuses).items()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", help="these clips (file stems)")
    ap.add_argument("--fps", type=float, default=30.0)
    args = ap.parse_args(argv)
    if not MOCAP.is_dir():
        print(f"skipped: {MOCAP} is not there (the shared motion capture)")
        return 0
    clips = args.only or sorted(p.stem for p in MOCAP.glob("*.bvh"))
    print(HEAD)
    for clip in clips:
        motion = load_bvh(MOCAP / f"{clip}.bvh").motion
        t = time.perf_counter()
        try:
            r = clean_clip(motion, fps=args.fps)
        except SketchmotionError as e:
            print(f"{clip:<44} not cleaned: {e}")
            continue
        print(line(clip, r, time.perf_counter() - t), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
