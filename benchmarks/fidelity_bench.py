"""Synthesized against real: every jump and run clip in ../shared/mocap, its root-keyed sketch
(takeoff, peak and landing of its first flight, or its first two for runs; carried to
adult-male by standing COM height: sketchmotion.capture) synthesized with the default options
and measured beside the clip: flight time, takeoff crouch (lowest COM before takeoff over
standing COM height), landing dip, flight rise, COM height RMS (fraction of standing), knee and
hip flexion at the deepest crouch. Targets: flight, crouch, dip and rise within 10% of the
performer's, COM RMS under 0.05. A second table changes one term at a time on the two standing
jump clips (which term keeps the crouch from the performer's).

    .venv/bin/python benchmarks/fidelity_bench.py [--only CLIP ...] [--no-terms]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from sketchmotion.capture.fidelity import compare
from sketchmotion.errors import SketchmotionError
from sketchmotion.io.bvh import load_bvh

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"
# clip -> flights in the sketch (a run's stride keyed over two flights); the kick and the
# pirouettes are neither jumps nor runs
CLIPS = {"cmu_01_01_forward_jumps": 1, "sfu_0005_2FeetJump001": 1, "sfu_0005_JumpRope001": 1,
         "cmu_05_17_grand_jete_en_tournant_ccrig": 1, "cmu_05_05_jete_en_tournant_ccrig": 1,
         "cmu_05_13_small_jetes_pirouette_ccrig": 1, "sfu_0005_Jogging001": 2, "bandai1_run_normal_001": 2,
         "bandai2_run_normal_001": 2, "bandai1_dash_normal_001": 2, "bandai1_dash_active_001": 2}
VARIANTS = {"default": {}, "no prior": {"use_prior": False}, "sketch start": {"start": "sketch"},
            "free ends (rest 0)": {"weights": {"rest": 0.0}}, "dof_velocity 0.1": {"weights": {"dof_velocity": 0.1}},
            "mass_displacement 1": {"weights": {"mass_displacement": 1.0}}}
RATIOS = ("flight_s", "crouch", "dip", "rise")


def line(name, r, seconds):
    real, syn = r["real"], r["synthesized"]
    ratios = " ".join(f"{syn[k] / real[k]:6.3f}" for k in RATIOS)
    met = all(abs(syn[k] / real[k] - 1) <= 0.10 for k in RATIOS) and r["com_rms"] < 0.05
    return (f"{name:<40} {r['solution'].report.status:<14} {seconds:5.1f} "
            f"{real['flight_s']:.3f}/{syn['flight_s']:.3f} {real['crouch']:.3f}/{syn['crouch']:.3f} "
            f"{real['dip']:.3f}/{syn['dip']:.3f} {real['rise']:.3f}/{syn['rise']:.3f} {ratios} "
            f"{r['com_rms']:.3f} {real['knee_deg']:5.1f}/{syn['knee_deg']:5.1f} {real['hip_deg']:5.1f}/{syn['hip_deg']:5.1f}"
            f" {'yes' if met else 'no'}")


HEAD = (f"{'clip':<40} {'status':<14} {'s':>5} flight(real/syn) crouch      dip         rise        "
        f"{'ratios: flight crouch dip rise':<30} COMrms knee(deg)   hip(deg)    targets")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", help="these clips (file stems)")
    ap.add_argument("--no-terms", action="store_true", help="skip the table of one term changed at a time")
    args = ap.parse_args(argv)
    if not MOCAP.is_dir():
        print(f"skipped: {MOCAP} is not there (the shared motion capture)")
        return 0
    clips = {c: CLIPS.get(c, 1) for c in args.only} if args.only else CLIPS
    print(HEAD)
    for clip, flights in clips.items():
        motion = load_bvh(MOCAP / f"{clip}.bvh").motion
        t = time.perf_counter()
        try:
            r = compare(motion, flights=flights)
        except SketchmotionError as e:
            print(f"{clip:<40} not measured: {e}")
            continue
        print(line(clip, r, time.perf_counter() - t), flush=True)
    if args.no_terms:
        return 0
    print("\none term changed at a time (the standing jumps)")
    print(HEAD)
    for clip in ("cmu_01_01_forward_jumps", "sfu_0005_2FeetJump001"):
        motion = load_bvh(MOCAP / f"{clip}.bvh").motion
        for label, opts in VARIANTS.items():
            t = time.perf_counter()
            r = compare(motion, **opts)
            print(line(f"{clip[:22]} {label}", r, time.perf_counter() - t), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
