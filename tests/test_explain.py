"""Why a key is not met: the keys a result misses, each with the physics that overrode it."""
import json
import math

import numpy as np
import pytest

import sketchmotion as sm
from sketchmotion.examples import example_path
from sketchmotion.explain import G, describe, unmet_keys
from sketchmotion.kinematics.chunked import com_path
from sketchmotion.motion import sketch_from_dict


@pytest.fixture(scope="module")
def high_peak():
    """The broad jump with its peak keyed 30 cm higher than its flight time allows."""
    data = json.loads(example_path("broad-jump").read_text())
    (peak,) = [k for k in data["keyframes"] if k["frame"] == 33]
    peak["values"]["pelvis:ty"] += 0.3
    return sm.synthesize(sketch_from_dict(data), progress=False)


def test_a_peak_the_flight_time_forbids_is_explained_by_the_parabola(high_peak):
    sol = high_peak
    assert sol.report.status == "converged"
    misses = {(m["frame"], m["dof"]): m for m in unmet_keys(sol)}
    m = misses[(33, "pelvis:ty")]
    assert m["off"] > 0.15 and m["unit"] == "m" and not m["hard"]
    kind, a, b = next(s for s in sol.problem.stages if s[1] <= 33 <= s[2])
    assert kind == "flight"
    t = (b - a + 2) / sol.motion.fps
    text = describe(m)
    assert f"flight over frames {a}..{b} ({t:.2f} s)" in text and f"{100 * G * t * t / 8:.0f} cm above them" in text
    need = float(text.split("takes a flight of ")[1].split(" s")[0])
    assert need == pytest.approx(math.sqrt(t * t + 8 * m["off"] / G), abs=0.006)
    # the claim read off the motion itself: its COM in the air falls at g, so at each flight
    # frame it is g (t - t_a)(t_b - t) / 2 above the chord of the flight's first and last frames
    # (g t_f^2 / 8 at the middle of their span t_f)
    C = com_path(sol.motion.character, sol.motion.q)
    f = np.arange(a, b + 1)
    chord = C[a, 1] + (C[b, 1] - C[a, 1]) * (f - a) / (b - a)
    rise = 0.5 * G * (f - a) * (b - f) / sol.motion.fps ** 2
    assert np.abs(C[f, 1] - chord - rise).max() < 2e-3
    # ground-stage keys the solver traded away are called soft
    assert all("soft key" in x["reason"] for k, x in misses.items() if k[0] in (25, 41))


def test_keys_met_are_not_listed_and_tolerances_apply(high_peak):
    sol = high_peak
    everything = unmet_keys(sol, tol_m=0.0, tol_deg=0.0)
    assert len(everything) == sum(len(k.values) for k in sol.sketch.keyframes)      # nothing met exactly
    loose = unmet_keys(sol, tol_m=1.0, tol_deg=180.0)
    assert loose == []
    offs = {(m["frame"], m["dof"]): m["off"] for m in everything}
    ch, q = sol.motion.character, sol.motion.q
    for k in sol.sketch.keyframes:
        for dof, v in k.values.items():
            assert offs[(k.frame, dof)] == pytest.approx(abs(v - q[k.frame, ch.dof_index(dof)]), abs=1e-12)
    assert np.isfinite([m["off"] for m in everything]).all()
