"""Experiment (about 15 s): which of the pose prior's seed transitions are real flights, and what
the prior does without the ones that are not. A seed transition is a takeoff and a landing
around a detected flight stage; the flight's ``fall`` (the COM's fitted vertical acceleration,
sketchmotion.detect.fall) says whether the body was free then. Prints the DeepMimic seed's
transitions with their falls, then for the default seed and for one of its free falls only
(falls within 3 m/s^2 of -9.81 or too short to fit, under 4 frames): the leave-one-out table
(DeepMimic; DeepMimic + ../shared/mocap when present) and the broad jump and twist jumps
synthesized with it (objective, steps, the first takeoff's crouch: deepest knee / hip, takeoff
knee / hip, lowest COM as a fraction of standing, the examples the suggestion used).

    .venv/bin/python benchmarks/experiments/seed_free_falls.py
"""
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import sketchmotion as sm  # noqa: E402
from pose_prior import PosePrior, PoseStore  # noqa: E402
from prior_vs_heuristic import MOCAP, UNTIL_CONVERGED, measures  # noqa: E402
from sketchmotion.detect import detect  # noqa: E402
from sketchmotion.detect.fall import is_free_fall  # noqa: E402
from sketchmotion.prior import DEEPMIMIC, _motions, examples_from_motion  # noqa: E402


def seed_examples(sources):
    """(clip, example, fall of its flight or None) for every seed transition of ``sources``."""
    out = []
    for s in sources:
        for name, m in _motions(s):
            flights = {st.first: st for st in detect(m).stages if st.kind == "flight"}
            for ex in examples_from_motion(m, "mocap", name):
                out.append((name, ex, flights[ex.meta["takeoff_frame"] + 1].fall))
    return out


def prior_of(examples):
    st = PoseStore(Path(tempfile.mkdtemp()) / "seed.sqlite")
    st.add_many([ex for _, ex, _ in examples])
    return PosePrior(st)


def free(examples):
    return [e for e in examples if e[2] is None or is_free_fall(e[2])]


def main():
    dm = seed_examples([DEEPMIMIC])
    print(f"{'DeepMimic seed transition':<28} {'takeoff':>7} {'landing':>7} {'flight s':>8} {'fall m/s^2':>10}  kept")
    for name, ex, fall in dm:
        t0, t1, fps = ex.meta["takeoff_frame"], ex.meta["landing_frame"], ex.meta["fps"]
        print(f"{name:<28} {t0:7d} {t1:7d} {(t1 - t0 - 1) / fps:8.3f} "
              + (f"{fall:10.1f}" if fall is not None else f"{'(short)':>10}")
              + f"  {'yes' if fall is None or is_free_fall(fall) else 'no'}")
    seeds = {"default": dm, "free falls only": free(dm)}
    both = seed_examples([DEEPMIMIC, str(MOCAP)]) if MOCAP.is_dir() else None
    print(f"\n{'leave-one-out (cm)':<40} {'n':>4} {'KNN':>6} {'db mean':>8} {'sketch pose':>12}")
    rows = [(k, v) for k, v in seeds.items()]
    if both is not None:
        rows += [("default + shared mocap", both), ("free falls only + shared mocap", free(both))]
    for label, exs in rows:
        r = prior_of(exs).leave_one_out(3)
        has = ~np.isnan(r["sketch_pose"])
        print(f"{label:<40} {len(exs):4d} {100 * r['knn'].mean():6.1f} {100 * r['database_mean'].mean():8.1f} "
              f"{100 * r['sketch_pose'][has].mean():12.1f}   (DeepMimic ones: KNN {100 * r['knn'][has].mean():.1f}, "
              f"mean {100 * r['database_mean'][has].mean():.1f})")
    print(f"\n{'synthesis':<34} {'objective':>9} {'steps':>5} {'crouch knee/hip':>16} {'takeoff':>9} "
          f"{'COM low':>7}  examples used (their flights' falls)")
    for label, exs in seeds.items():
        pr = prior_of(exs)
        falls = {i + 1: e[2] for i, e in enumerate(exs)}
        for sketch in ("broad-jump", "twist-jumps"):
            sol = sm.synthesize(sketch, prior=pr, progress=False, options=UNTIL_CONVERGED)
            (_, a, b) = sol.problem.stages[0]
            m = measures(sol.problem.character, sol.motion.q, a, b)
            used = sol.report.prior_examples[0]
            desc = ", ".join(f"{exs[i - 1][0].split(':')[-1]} {'short' if falls[i] is None else f'{falls[i]:.1f}'} "
                             f"x{w:.2f}" for i, w in zip(used["examples"], used["weights"]))
            print(f"{sketch + ', ' + label:<34} {sol.report.objective:9.2f} {sol.report.iterations:5d} "
                  f"{m[0]:8.0f} / {m[1]:<5.0f} {m[2]:4.0f} / {m[3]:<3.0f} {m[4]:7.2f}  {desc}")


if __name__ == "__main__":
    main()
