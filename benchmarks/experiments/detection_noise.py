"""Experiment (about 20 s): what the noise options do as capture noise grows. White noise of
sigma per axis is added to each frame's root translation (every body point jitters by sigma:
tests/flight_reference.py: with_jitter) of three clean clips; F1 of 'in flight' (and flight
stages found) against the marker reference of the clean clip, for the default detector,
Gaussian smoothing of 1 or 2 frames (``smooth``) and the tolerance raised to four times the
measured jitter (``noise_tol``, whose measured jitter is shown).

    .venv/bin/python benchmarks/experiments/detection_noise.py
"""
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))
MOCAP = ROOT.parent / "shared" / "mocap"

from flight_reference import count_runs, f1_score, reference_flight, with_jitter  # noqa: E402

from sketchmotion.detect import detect  # noqa: E402
from sketchmotion.io.bvh import load_bvh  # noqa: E402

CLIPS = ["sfu_0005_2FeetJump001", "cmu_01_01_forward_jumps", "bandai2_run_normal_001"]
SIGMAS_MM = [0, 1, 2, 3, 5, 10]
VARIANTS = {"default": {}, "smooth=1": {"smooth": 1.0}, "smooth=2": {"smooth": 2.0}, "noise_tol": {"noise_tol": True}}


def main():
    if not MOCAP.is_dir():
        print(f"no clips in {MOCAP}: skipped")
        return
    head = f"{'clip':<26} {'fps':>4} {'sigma mm':>8} " + " ".join(f"{v:>13}" for v in VARIANTS) + f" {'jitter mm':>9}"
    print("F1 / flight stages against the clean clip's reference (its stages in brackets)")
    print(head)
    print("-" * len(head))
    for stem in CLIPS:
        imp = load_bvh(MOCAP / f"{stem}.bvh")
        m = imp.motion.frames(1, imp.motion.n_frames) if stem.startswith("cmu_01_01") else imp.motion
        ref = reference_flight(imp.character, m)
        for s in SIGMAS_MM:
            noisy = with_jitter(m, s / 1000.0)
            dets = {k: detect(noisy, **kw) for k, kw in VARIANTS.items()}
            cells = [f"{f1_score(d.in_flight(), ref):.3f} / {count_runs(d.in_flight()):3d}" for d in dets.values()]
            print(f"{stem[:26]:<26} {m.fps:4.0f} {s:8d} " + " ".join(f"{c:>13}" for c in cells)
                  + f" {1000 * dets['noise_tol'].params['jitter_m']:9.2f}" + (f"   ({count_runs(ref)})" if s == 0 else ""))


if __name__ == "__main__":
    main()
