"""Experiment (about 40 s): how the soft momentum-curve shapes (figure 6's invariants,
``weights['curve_shape']``, default 1) shape the broad jump's crouch, with and without the
prior's transition poses, alone and with the centre-of-pressure term (``weights['pressure']``).

Per row: the deepest knee / hip flexion before takeoff and at the takeoff frame, the lowest COM
(fraction of standing), the worst distance of the centre of pressure outside the soles
(``pressure_outside_support``, m), the mass displacement and the curve shapes' penalties in the
objective, steps and objective; every solve run to convergence. The takeoff stage's forward
linear momentum knot p2 (kg m/s) says how far back the shapes make the body move first: p2 < p1
= 0 and p2, p3 on opposite sides of p4 ask for a dip below the resting 0 before the push.

    .venv/bin/python benchmarks/experiments/curve_shape_weight.py [WEIGHT ...]   (default: 1 0.3 0.1 0.03)
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import sketchmotion as sm  # noqa: E402
from prior_vs_heuristic import UNTIL_CONVERGED, measures  # noqa: E402


def row(label, weights, **kw):
    sol = sm.synthesize("broad-jump", progress=False, options=UNTIL_CONVERGED, weights=weights, **kw)
    pb, q = sol.problem, sol.motion.q
    (_, a, b) = pb.stages[0]
    m = measures(pb.character, q, a, b)
    terms = sol.report.objective_terms
    shapes = sum(v for k, v in terms.items() if k.startswith("curve_shape"))
    off, _ = pb.params["ground0.linear"]
    p2_forward = sol.params[off + 3 + 2]                  # knot p2, z (the jump's direction)
    print(f"{label:<36} {m[0]:5.0f} / {m[1]:3.0f} {m[2]:5.0f} / {m[3]:2.0f} {m[4]:8.2f} "
          f"{sol.quality()['pressure_outside_support']:8.2f} {terms['mass_displacement']:8.2f} {shapes:7.2f} "
          f"{p2_forward:8.1f} {sol.report.iterations:6d} {sol.report.objective:9.2f}", flush=True)


def main():
    weights = [float(a) for a in sys.argv[1:]] or [1.0, 0.3, 0.1, 0.03]
    head = (f"{'broad jump':<36} {'crouch knee/hip':>15} {'takeoff':>9} {'COM low':>8} {'CoP out':>8} "
            f"{'mass d.':>8} {'shapes':>7} {'p2 fwd':>8} {'steps':>6} {'objective':>9}")
    print(head)
    print("-" * len(head))
    for w in weights:
        for prior in (True, False):
            row(f"curve_shape {w:g}, {'prior' if prior else 'no prior'}", {"curve_shape": w}, use_prior=prior)
    for w in (weights[0], min(weights)):
        row(f"curve_shape {w:g}, prior, pressure 10", {"curve_shape": w, "pressure": 10.0})
    for prior in (True, False):           # the middle ground: weak shapes, a mild push term
        row(f"curve_shape 0.1, {'prior' if prior else 'no prior'}, pressure 1", {"curve_shape": 0.1, "pressure": 1.0},
            use_prior=prior)
    print("angles in deg (joint positions: transitions.leg_flexion); COM: fraction of standing; m")


if __name__ == "__main__":
    main()
