"""Experiment (about 30 s): where the floor would have to push. For synthesized motions and for
real clips, the centre of pressure that each ground frame's change of momentum needs
(:func:`sketchmotion.kinematics.pressure.pressure_centre`), measured against the box of the
soles that support the body at that frame (:func:`~sketchmotion.kinematics.pressure.pressure_outside`):
per motion the share of ground frames where it lies more than 5 cm outside, and the median,
90th percentile and largest distance outside (cm).

Synthesized motions: the problem's contacts hold the soles. Real clips (../shared/mocap,
pybullet's DeepMimic jump): the detector's supporting foot contacts, the floor it estimates,
every frame subsampled to 30 fps like the examples (a force is a second difference: at 120 fps
the capture's jitter is four times louder), the character's mass model de Leva's (not the
performer's). The momentum rules of the paper's section 6 do not place the centre of pressure, so the
synthesized rows show what they leave; the real rows how far the same measurement strays on
motion a floor did hold up.

    .venv/bin/python benchmarks/experiments/centre_of_pressure.py
"""
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

import sketchmotion as sm  # noqa: E402
from sketchmotion.detect import detect  # noqa: E402
from sketchmotion.kinematics import center_of_mass  # noqa: E402
from sketchmotion.kinematics.pressure import pressure_outside  # noqa: E402
from sketchmotion.character.geometry import sole_points  # noqa: E402
from prior_vs_heuristic import UNTIL_CONVERGED  # noqa: E402  (the solves run to convergence)
from sketchmotion.solve.report import ground_pressure  # noqa: E402
from sketchmotion.transitions import leg_flexion  # noqa: E402

MOCAP = Path(__file__).resolve().parents[2].parent / "shared" / "mocap"
CLIPS = ("cmu_01_01_forward_jumps", "sfu_0005_2FeetJump001", "sfu_0005_JumpRope001", "sfu_0005_Jogging001",
         "bandai2_run_normal_001")


def row(label, d, extra=""):
    d = d[np.isfinite(d)]
    if not len(d):
        return
    print(f"{label:<46} {len(d):7d} {np.mean(d > 0.05):9.2f} {100 * np.median(d):8.1f} "
          f"{100 * np.percentile(d, 90):8.1f} {100 * d.max():8.1f}   {extra}")


def _crouch(sol) -> str:
    """The first ground stage's deepest knee / hip flexion (deg) and lowest COM (fraction of standing)."""
    ch, q = sol.problem.character, sol.motion.q
    (_, a, b) = sol.problem.stages[0]
    knee, hip = leg_flexion(ch, q)
    y = center_of_mass(ch, torch.as_tensor(np.array(q))).numpy()[:, 1]
    y0 = center_of_mass(ch, torch.as_tensor(ch.default_q()[None])).numpy()[0, 1]
    return f"crouch {knee[a:b + 1].max():.0f} / {hip[a:b + 1].max():.0f} deg, COM {y[a:b + 1].min() / y0:.2f}"


def synthesized(label, **kw):
    t = time.perf_counter()
    sol = sm.synthesize(progress=False, options=UNTIL_CONVERGED, **kw)
    seconds = time.perf_counter() - t
    pb = sol.problem
    for name, q in (("sketch", pb.q_sketch), ("synthesized", sol.motion.q)):
        if name == "sketch" and (kw.get("use_prior") is False or "weights" in kw):
            continue
        row(f"{label}, {name}", ground_pressure(pb, q),
            "" if name == "sketch" else _crouch(sol) + f"; {sol.report.iterations} steps ({sol.report.status}), {seconds:.1f} s")


def real(label, motion):
    det = detect(motion)
    step = max(1, int(round(motion.fps / 30)))
    ch = motion.character
    holds = []
    for c in det.contacts:
        if c.support and ch.bodies[ch.body_index(c.body)].segment in ("foot", "toes"):
            k = ch.body_index(c.body)
            holds.append((k, sole_points(ch.bodies[k]), [f // step for f in c.frames if f % step == 0]))
    d = pressure_outside(ch, motion.q[::step], motion.fps / step, holds, floor=float(det.params["ground"]))
    held = np.zeros(len(d), bool)
    for _, _, f in holds:
        held[f] = True
    inner = held & np.r_[False, held[:-1]] & np.r_[held[1:], False]       # a held frame between held ones
    row(label, d[inner])


def main():
    head = f"{'motion':<46} {'frames':>7} {'> 5 cm':>9} {'median':>8} {'90%':>8} {'max':>8}"
    print(head)
    print("-" * len(head))
    synthesized("broad jump", sketch="broad-jump")
    synthesized("broad jump, no prior", sketch="broad-jump", use_prior=False)
    synthesized("twist jumps", sketch="twist-jumps")
    for w in (1.0, 10.0):
        synthesized(f"broad jump, pressure {w:g}", sketch="broad-jump", weights={"pressure": w})
        synthesized(f"broad jump, no prior, pressure {w:g}", sketch="broad-jump", use_prior=False, weights={"pressure": w})
    synthesized("twist jumps, pressure 10", sketch="twist-jumps", weights={"pressure": 10.0})
    if MOCAP.is_dir():
        from sketchmotion.io.bvh import load_bvh
        for c in CLIPS:
            if (MOCAP / f"{c}.bvh").exists():
                real(c, load_bvh(MOCAP / f"{c}.bvh").motion)
    try:
        from sketchmotion.io.deepmimic import clip_paths, load_deepmimic
        real("deepmimic jump", load_deepmimic(clip_paths()["jump"]))
    except Exception as e:                    # pybullet not installed: no DeepMimic clips
        print(f"(DeepMimic jump skipped: {e})")
    print("cm outside the box of the supporting soles; ground frames between two ground frames\n")
    # the default objective at the default's folded crouch and at the one weights['pressure'] = 10
    # ends in (same problem layout: the term adds no parameters)
    from sketchmotion.problem import evaluate
    runs = [("default", sm.synthesize("broad-jump", progress=False, options=UNTIL_CONVERGED)),
            ("pressure 10", sm.synthesize("broad-jump", progress=False, options=UNTIL_CONVERGED,
                                          weights={"pressure": 10.0}))]
    pb = runs[0][1].problem
    kinds = {}
    for label, sol in runs:
        ev = evaluate(pb, torch.as_tensor(np.array(sol.motion.q)), torch.as_tensor(np.array(sol.params)))
        for k, v in ev.residuals.items():
            kinds.setdefault(k.split(":")[0], {})[label] = kinds.get(k.split(":")[0], {}).get(label, 0.0) + float((v ** 2).sum())
    print(f"{'the default objective, by term':<34}" + "".join(f"{label:>14}" for label, _ in runs))
    for k, v in kinds.items():
        print(f"{k:<34}" + "".join(f"{v[label]:14.2f}" for label, _ in runs))
    print(f"{'total':<34}" + "".join(f"{sum(v[label] for v in kinds.values()):14.2f}" for label, _ in runs))


if __name__ == "__main__":
    main()
