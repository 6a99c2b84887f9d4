"""Experiment (about 45 s per setting): how the continuation's refusal factor
(``SolveOptions.refusal_factor``, the damping's growth after a refused trial) moves twelve
syntheses: the broad jump, the twist jumps, 2 and 4 jumps in a row, the broad jump on the adult
female, stiff-knee and three-legged characters, with and without the prior, and the broad and
twist jumps without it. Per case: steps, objective, status; then the totals.

    .venv/bin/python benchmarks/experiments/continuation_settings.py [FACTOR ...]   (default: 10 3 4)

The continuation is chaotic in its settings: a smaller factor settles most cases sooner and
lower, and sends another into a basin it does not leave (the numbers are in the option's comment).
"""
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import sketchmotion as sm  # noqa: E402
from sketchmotion.character import preset  # noqa: E402
from sketchmotion.solve.torch_solver import SolveOptions  # noqa: E402
from synthesis_bench import jumps  # noqa: E402


def cases():
    out = [("broad jump", "broad-jump", {}), ("twist jumps", "twist-jumps", {}),
           ("2 jumps", jumps(2), {}), ("4 jumps", jumps(4), {})]
    for ch in ("adult-female", "stiff-knee", "three-legged"):
        out += [(ch, "broad-jump", {"character": preset(ch)}),
                (ch + ", no prior", "broad-jump", {"character": preset(ch), "use_prior": False})]
    return out + [("broad jump, no prior", "broad-jump", {"use_prior": False}),
                  ("twist jumps, no prior", "twist-jumps", {"use_prior": False})]


def main():
    factors = [float(a) for a in sys.argv[1:]] or [10.0, 3.0, 4.0]
    todo = cases()
    sm.synthesize("broad-jump", progress=False)            # imports and first-call costs, untimed
    results = {}
    for f in factors:
        results[f] = []
        for label, sketch, kw in todo:
            t = time.perf_counter()
            sol = sm.synthesize(sketch, progress=False, options=SolveOptions(refusal_factor=f, progress=False), **kw)
            results[f].append((sol.report, time.perf_counter() - t))
    head = f"{'case':<26}" + "".join(f"{'factor ' + format(f, 'g'):>30}" for f in factors)
    print(head)
    print("-" * len(head))
    for i, (label, _, _) in enumerate(todo):
        cells = [f"{r.iterations:3d} steps {r.objective:8.2f} {r.status[:11]:>11}" for r, _ in (results[f][i] for f in factors)]
        print(f"{label:<26}" + "".join(f"{c:>30}" for c in cells))
    print(f"{'total steps / seconds':<26}" + "".join(
        f"{sum(r.iterations for r, _ in results[f]):>17d} / {sum(t for _, t in results[f]):8.1f} s  " for f in factors))


if __name__ == "__main__":
    main()
