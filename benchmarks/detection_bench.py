"""Constraint and stage detection on every shared mocap clip: flight-stage agreement with an
independent marker-height/speed reference (tests/flight_reference.py) and timings.

Prints, per clip: frames, F1 of 'in flight' and flight stages found vs the reference, for the
default detector (also with a 2-frame collar: frames within two frames of a reference take-off or
touch-down not scored) and its two noise options (Gaussian smoothing of 2 frames; tolerance
raised to 4x the measured jitter), plus the detection time, and how well the reference agrees with
itself: the lowest F1 of the reference against its variants with the height threshold at 2 or 4 cm
(3 cm) and the speed threshold at 0.3 or 0.8 m/s (0.5). Where that is low (flights of a few frames,
a toe that leaves the floor slowly), a frame-level F1 of the detector cannot be read more finely.
A summary line counts the jump and run clips (the target set, by name) at F1 >= 0.9 and
gives F1 pooled over all their frames. A second table asks physics where the two disagree: the
mean vertical acceleration of the COM (tests/flight_reference.py: com_vertical_acceleration, the
de Leva model on the clip's skeleton, a 0.06 s Savitzky-Golay second derivative) over the frames
both call flight, those only the detector calls flight and those only the reference does: in
flight the COM falls at g, where the floor holds it the acceleration is above that. A third
table asks the same of whole stages: of the flights lasting 0.1 s or more that each method
finds, how many have a COM that falls at g (the parabola fitted over the stage within 3 m/s^2 of
-9.81: sketchmotion.detect.fall).
"""
from __future__ import annotations

import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
MOCAP = ROOT.parent / "shared" / "mocap"
JUMP_OR_RUN = re.compile(r"jump|jete|run|dash|jog", re.IGNORECASE)    # the "jump and run clips"

from flight_reference import com_vertical_acceleration, count_runs, f1_score, reference_flight  # noqa: E402

from sketchmotion.detect import detect  # noqa: E402
from sketchmotion.detect.fall import com_heights, fitted_fall, is_free_fall  # noqa: E402
from sketchmotion.io.bvh import load_bvh  # noqa: E402


def main():
    files = sorted(MOCAP.glob("*.bvh"))
    if not files:
        print(f"no clips in {MOCAP}: skipped")
        return
    variants = {"default": {}, "smooth=2": {"smooth": 2.0}, "noise_tol": {"noise_tol": True}}
    names = ["default F1/st", "F1 collar 2"] + [v + " F1/st" for v in variants if v != "default"]
    head = (f"{'clip':<44} {'frames':>6} {'ref st':>6} " + " ".join(f"{v:>16}" for v in names)
            + f" {'ref self-F1':>11} {'time s':>7}")
    print(head)
    print("-" * len(head))
    pooled, per_clip = np.zeros(3), []           # the jump and run clips: (TP, FP, FN) frames, F1 per clip
    physics = []                                 # per clip: COM a_y over agreed / detector-only / reference-only flight
    falls = []                                   # per clip: fitted falls of the detector's and the reference's long flights
    for f in files:
        imp = load_bvh(f)
        m = imp.motion.frames(1, imp.motion.n_frames) if f.name.startswith("cmu_01_01") else imp.motion
        ref = reference_flight(imp.character, m)
        cells, t_default = [], 0.0
        for name, kw in variants.items():
            t = time.perf_counter()
            det = detect(m, **kw)
            dt = time.perf_counter() - t
            fl = det.in_flight()
            if name == "default":
                t_default = dt
                a = com_vertical_acceleration(m)
                physics.append((f.stem, [(a[sel].mean() if sel.any() else np.nan, int(sel.sum()))
                                         for sel in (fl & ref, fl & ~ref, ~fl & ref)]))
                y = com_heights(m)
                falls.append((f.stem, [_long_flight_falls(y, x, m.fps) for x in (fl, ref)]))
                if JUMP_OR_RUN.search(f.stem):
                    pooled += [np.sum(fl & ref), np.sum(fl & ~ref), np.sum(~fl & ref)]
                    per_clip.append(f1_score(fl, ref))
            cells.append(f"{f1_score(fl, ref):.3f} / {count_runs(fl):3d}")
            if name == "default":
                cells.append(f"{f1_score(fl, ref, collar=2):.3f}")
        self_f1 = min(f1_score(reference_flight(imp.character, m, h, v), ref)
                      for h, v in ((0.02, 0.5), (0.04, 0.5), (0.03, 0.3), (0.03, 0.8)))
        print(f"{f.stem[:44]:<44} {m.n_frames:6d} {count_runs(ref):6d} " + " ".join(f"{c:>16}" for c in cells)
              + f" {self_f1:11.3f} {t_default:7.2f}")
    tp, fp, fn = pooled
    print(f"\njump and run clips ({len(per_clip)}: names with jump, jete, run, dash, jog): F1 >= 0.9 on "
          f"{sum(x >= 0.9 for x in per_clip)}; pooled over their frames {2 * tp / (2 * tp + fp + fn):.3f} "
          f"({tp:.0f} flight frames agreed, {fp:.0f} extra, {fn:.0f} missed)")
    print()
    head = (f"{'COM vertical acceleration, m/s^2 (frames)':<44} {'both: flight':>16} {'detector only':>16} "
            f"{'reference only':>16}")
    print(head)
    print("-" * len(head))
    for stem, cells in physics:
        print(f"{stem[:44]:<44} " + " ".join((f"{v:+8.1f} ({n:4d})" if n else "n/a").rjust(16) for v, n in cells))
    print()
    head = (f"{'flights of 0.1 s or more: at g / all':<44} {'detector':>10} {'reference':>10}   "
            "falls not at g (detector), m/s^2")
    print(head)
    print("-" * len(head))
    for stem, (d, r) in falls:
        print(f"{stem[:44]:<44} " + " ".join(f"{sum(map(is_free_fall, x)):4d} / {len(x):3d}" for x in (d, r))
              + "   " + " ".join(f"{v:+.1f}" for v in d if not is_free_fall(v)))
    print()
    clip = MOCAP / "cmu_01_01_forward_jumps.bvh"
    if clip.exists():
        m = load_bvh(clip).motion
        ts = []
        for _ in range(3):
            t = time.perf_counter()
            detect(m)
            ts.append(time.perf_counter() - t)
        print(f"detect on {clip.name} ({m.n_frames} frames, 120 fps, feet + hands): best {min(ts):.2f} s")


def _long_flight_falls(y, flight, fps, min_seconds=0.1) -> list[float]:
    """Fitted falls (m/s^2) of the runs of ``flight`` lasting at least ``min_seconds``."""
    d = np.diff(np.r_[0, flight.astype(int), 0])
    runs = zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1)
    return [fitted_fall(y, fps, a, b) for a, b in runs if (b - a + 1) / fps >= min_seconds and b - a + 1 >= 4]


if __name__ == "__main__":
    main()
