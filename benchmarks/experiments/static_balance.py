"""Experiment (about 40 s): the static-balance weight (``weights['static_balance']``, the COM's
horizontal distance to the support's centre on the first and last ground stages, per m^2 and
frame; default 10) against where real jumpers keep their COM. Per weight, with and without the
prior: the broad jump's deepest knee / hip flexion before takeoff and at the takeoff frame
(:func:`prior_vs_heuristic.measures`), its lowest COM (fraction of standing), the COM's
forward offset from the feet's centre (the mean of the foot and toe bodies' origins and end
sites) at the deepest knee and at takeoff, the centre of pressure's worst distance outside the
soles (``pressure_outside_support``), steps and objective. Real rows (../shared/mocap): the
same offsets, mean (min-max) over the takeoffs of flights longer than 0.2 s. Then the push
from the lowest COM to takeoff (time, rise, upward speed at takeoff; means over the takeoffs)
of the default broad jump and the real jumps: how deep a crouch the jump's size calls for.

    .venv/bin/python benchmarks/experiments/static_balance.py [WEIGHT ...]   (default: 10 30 100 300)
"""
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))

import sketchmotion as sm  # noqa: E402
from flight_reference import foot_markers  # noqa: E402
from sketchmotion.kinematics import center_of_mass  # noqa: E402
from sketchmotion.transitions import leg_flexion  # noqa: E402
from prior_vs_heuristic import CLIPS, MOCAP, UNTIL_CONVERGED, measures, takeoffs  # noqa: E402


def feet_centre(ch, q) -> np.ndarray:
    """(T, 3): the mean of the foot and toe bodies' origins and end sites (the flight
    reference's foot markers)."""
    return foot_markers(ch, q).mean(axis=1)


def offsets(ch, q, a, b):
    """The COM's offset from the feet's centre along the jump (m) at the deepest knee of frames
    a..b and at the takeoff frame b."""
    C = center_of_mass(ch, torch.as_tensor(np.array(q, dtype=np.float64))).numpy()
    ahead = C[min(b + 5, len(C) - 1)] - C[b]
    ahead[1] = 0.0
    ahead /= max(np.linalg.norm(ahead), 1e-9)
    off = (C - feet_centre(ch, q)) @ ahead
    i = a + int(np.argmax(leg_flexion(ch, q)[0][a:b + 1]))
    return off[i], off[b]


def push(ch, q, fps, a, b):
    """From the lowest COM of frames a..b to the takeoff frame b: seconds, rise (m), and the COM's
    upward speed at b (m/s)."""
    y = center_of_mass(ch, torch.as_tensor(np.array(q, dtype=np.float64))).numpy()[:, 1]
    i = a + int(np.argmin(y[a:b + 1]))
    return (b - i) / fps, y[b] - y[i], np.gradient(y, 1.0 / fps)[b]


def main():
    weights = [float(w) for w in sys.argv[1:]] or [10.0, 30.0, 100.0, 300.0]
    head = (f"{'motion':<30} {'deepest knee/hip':>16} {'takeoff':>9} {'COM low':>8} {'COM ahead: deepest':>19} "
            f"{'takeoff':>8} {'CoP out':>8} {'steps':>6} {'objective':>10}")
    print(head)
    print("-" * len(head))
    for w in weights:
        for prior in (True, False):
            sol = sm.synthesize("broad-jump", progress=False, use_prior=prior, weights={"static_balance": w},
                                options=UNTIL_CONVERGED)
            ch, q = sol.problem.character, sol.motion.q
            (_, a, b) = sol.problem.stages[0]
            m, (deep, off) = measures(ch, q, a, b), offsets(ch, q, a, b)
            label = f"balance {w:g}, {'prior' if prior else 'no prior'}"
            print(f"{label:<30} {m[0]:9.0f} / {m[1]:3.0f} {m[2]:4.0f} / {m[3]:2.0f} {m[4]:8.2f} {deep:19.3f} {off:8.3f} "
                  f"{sol.quality()['pressure_outside_support']:8.3f} {sol.report.iterations:6d} {sol.report.objective:10.2f}")
            sys.stdout.flush()
    real = []
    if MOCAP.is_dir():
        from sketchmotion.io.bvh import load_bvh
        real += [(c, load_bvh(MOCAP / f"{c}.bvh").motion) for c in CLIPS if (MOCAP / f"{c}.bvh").exists()]
    for c, motion in real:
        rows = np.array([offsets(motion.character, motion.q, a, b) for a, b in takeoffs(motion)])
        if len(rows):
            cell = lambda k: f"{rows[:, k].mean():.3f} ({rows[:, k].min():.2f}..{rows[:, k].max():.2f})"  # noqa: E731
            print(f"{c[:24] + f' x{len(rows)}':<30} {'':>16} {'':>9} {'':>8} {cell(0):>19} {cell(1):>8}")
    print("COM ahead: m along the jump, from the feet's centre; CoP out: m, the worst ground frame\n")
    # how deep a crouch the jump's size calls for: the push from the lowest COM to takeoff
    try:
        from sketchmotion.io.deepmimic import clip_paths, load_deepmimic
        real.append(("deepmimic jump", load_deepmimic(clip_paths()["jump"])))
    except Exception as e:                    # pybullet not installed: no DeepMimic clips
        print(f"(DeepMimic jump skipped: {e})")
    sol = sm.synthesize("broad-jump", progress=False)
    (_, a, b) = sol.problem.stages[0]
    print(f"{'push: lowest COM to takeoff':<30} {'seconds':>8} {'rise m':>7} {'up m/s':>7} {'rise / speed s':>15}")
    for label, rows in [("broad jump (default)", np.array([push(sol.problem.character, sol.motion.q, 30.0, a, b)]))] + \
            [(c, np.array([push(m.character, m.q, m.fps, a, b) for a, b in takeoffs(m)])) for c, m in real]:
        t, h, v = rows.mean(0)
        print(f"{label[:30]:<30} {t:8.2f} {h:7.2f} {v:7.2f} {h / v:15.3f}")


if __name__ == "__main__":
    main()
