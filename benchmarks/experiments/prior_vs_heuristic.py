"""Experiment (about 3 minutes): the broad jump with the pose prior's transition poses against
without them (the crouched start alone): deepest knee and hip flexion before takeoff and on
landing, and the angles at the takeoff frame.

    .venv/bin/python benchmarks/experiments/prior_vs_heuristic.py
"""
import numpy as np, sketchmotion as sm
for use in (True, False):
    sol = sm.synthesize("broad-jump", use_prior=use, progress=False)
    ch, q = sol.problem.character, sol.motion.q
    (_, a0, b0), _, (_, a2, b2) = sol.problem.stages
    knee = np.degrees(q[:, ch.dof_index("l_shank:rx")])
    i = ch.q_start[ch.body_index("l_thigh")]
    hip = np.degrees(2 * np.arcsin(np.clip(-q[:, i + 1], -1, 1)))       # flexion about -x
    print(f"prior={use}: before takeoff knee {knee[a0:b0+1].max():.0f} deg hip {hip[a0:b0+1].max():.0f} deg; "
          f"at takeoff (frame {b0}) knee {knee[b0]:.0f} hip {hip[b0]:.0f}; landing knee {knee[a2:b2+1].max():.0f} "
          f"hip {hip[a2:b2+1].max():.0f}; objective {sol.report.objective:.1f}; {sol.report.seconds:.0f} s", flush=True)
