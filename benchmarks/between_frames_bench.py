"""Between-frames figures (sketchmotion.kinematics.between) of the shipped examples on every
preset, for the problem as it is and the alternatives measured against it, and of the shared
captured clips. Prints two tables; about 10 minutes on 2 cores (20 syntheses; name variants on
the command line for those only, e.g. ``default``).

Variants: ``interval L only`` (no FlightSpin rows, DOF velocity weight 0.1: the problem before
the rigid reading), ``default`` (FlightSpin rows, DOF velocity 0.5), and ``bound 1080 deg/s``
(the default plus a soft segment-rotation bound).

Columns: status, steps, solve seconds, objective; the flight angular momentum's largest
deviation from its mean by central differences of the rigid bodies (kg m^2/s; relative where
|L| >= 2: SMALL_L), the COM of the C2 interpolant (8 samples per frame) off the flight's ballistic
path (mm), each segment's rotation per frame (largest, 99th percentile; degrees at 30 fps).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import sketchmotion as sm
from sketchmotion.kinematics.between import between_frames

PRESETS = ("adult-male", "adult-female", "child", "stiff-knee", "three-legged")
VARIANTS = {"interval L only": {"rigid_spin": False, "weights": {"dof_velocity": 0.1}}, "default": {},
            "bound 1080 deg/s": {"segment_speed": float(np.radians(1080.0))}}
MOCAP = Path(__file__).resolve().parents[1] / ".." / "shared" / "mocap"


def row(label, b, extra=""):
    r = b["segment_rotation"]
    return (f"| {label} {extra}| {b['flight_angular_momentum_deviation']:.4f} | {1000 * b['flight_smooth_com_off_path']:.2f} "
            f"| {r['max_deg_per_30th_s']:.0f} ({r['max_body']}) | {r['p99_deg_per_30th_s']:.1f} |")


def main(argv) -> None:
    only = set(argv) or {"interval L only", "default"}
    print("| example | preset | variant | status | steps | solve s | objective | L dev | COM off path mm | max deg (body) | p99 deg |")
    print("|---|---|---|---|---:|---:|---:|---:|---:|---|---:|")
    for ex in ("broad-jump", "twist-jumps"):
        for p in PRESETS:
            for name, kw in VARIANTS.items():
                if only and name not in only:
                    continue
                sol = sm.synthesize(ex, character=p, progress=False, **kw)
                r = sol.report
                b = sol.quality()["between_frames"]
                print(row(f"{ex} | {p} | {name}", b, f"| {r.status} | {r.iterations} | {r.seconds:.1f} | {r.objective:.2f} "),
                      flush=True)
    if not MOCAP.is_dir():
        print(f"({MOCAP} not found: no captured clips)")
        return
    from sketchmotion.detect import detect
    from sketchmotion.io import load_bvh
    print()
    print("| captured clip | fps | L dev | COM off path mm | max deg per 1/30 s (body) | p99 deg per 1/30 s |")
    print("|---|---:|---:|---:|---|---:|")
    for f in sorted(MOCAP.glob("*.bvh")):
        clip = load_bvh(f)
        m = clip.motion
        stages = [(s.kind, s.first, s.last) for s in detect(m).stages]
        b = between_frames(m.character, m.q, m.fps, stages)
        print(row(f"{f.stem} | {m.fps:g} ", b), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
