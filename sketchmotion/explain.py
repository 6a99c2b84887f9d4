"""Why a synthesized motion does not meet a key: each key the result misses by more than a
tolerance, with the physics that overrode it where that can be said (a flight's time fixes how
high its COM rises; a soft key is weighed against everything else)."""
from __future__ import annotations

import math

import numpy as np

from .kinematics.momentum import GRAVITY

G = float(-GRAVITY[1])
TOL_M = 0.02          # a key met within 2 cm ...
TOL_DEG = 5.0         # ... or 5 degrees counts as met


def _angle_deg(a, b) -> float:
    """The angle (deg) between two rotations given as quaternions (w, x, y, z)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(2.0 * math.acos(min(c, 1.0)))


def _flight_reason(dof: str, keyed: float, got: float, stage, fps: float) -> str:
    """The flight's say over a root translation key inside it."""
    kind, a, b = stage
    t = (b - a + 2) / fps                     # takeoff to touchdown: the flight's frames and the spans at its ends
    where = f"the frame is in the flight over frames {a}..{b} ({t:.2f} s), where the COM follows the parabola its takeoff and landing fix"
    if dof.endswith(":ty"):
        rise = G * t * t / 8.0
        more = keyed - got
        if more > 0:
            need = math.sqrt(t * t + 8.0 * more / G)
            return (f"{where}: it rises g t^2/8 = {100 * rise:.0f} cm above them, and {100 * more:.0f} cm more "
                    f"takes a flight of {need:.2f} s (retime the flight, or key the takeoff and landing higher)")
        return (f"{where}: it rises g t^2/8 = {100 * rise:.0f} cm above them; a lower peak takes a shorter flight "
                f"(retime it) or lower takeoff and landing keys")
    return (f"{where}: the COM's horizontal speed is constant in the air, so the landing key and the flight's time "
            "decide where it is at each frame")


def unmet_keys(solution, tol_m: float = TOL_M, tol_deg: float = TOL_DEG) -> list[dict]:
    """The keys of ``solution.sketch`` that ``solution.motion`` misses by more than ``tol_m``
    metres (translations) or ``tol_deg`` degrees (Euler angles, quaternion joints): per key its
    frame, DOF, keyed and resulting values, how far off (``off``, m or deg, with ``unit``),
    whether it was hard, and ``reason``: what overrode it."""
    sk = solution.sketch
    if sk is None:
        raise ValueError("the solution keeps no sketch to compare with")
    ch, q, fps = solution.motion.character, solution.motion.q, solution.motion.fps
    root = ch.bodies[0].name if ch.bodies[0].joint.type == "free" else None
    stages = [tuple(s) for s in solution.problem.stages]
    out = []
    for k in sk.keyframes:
        for dof, value in sorted(k.values.items()):
            if dof.endswith(":quat"):
                s = ch.dof_index(f"{dof[:-5]}:qw")
                got = q[k.frame, s:s + 4]
                off, unit, tol = _angle_deg(value, got), "deg", tol_deg
                keyed, result = list(map(float, value)), got.tolist()
            else:
                i = ch.dof_index(dof)
                angle = dof.split(":")[1].startswith("r")
                keyed, result = float(value), float(q[k.frame, i])
                off = abs(math.degrees(keyed - result)) if angle else abs(keyed - result)
                unit, tol = ("deg", tol_deg) if angle else ("m", tol_m)
            if off <= tol:
                continue
            stage = next((st for st in stages if st[1] <= k.frame <= st[2]), None)
            if stage is not None and stage[0] == "flight" and root is not None and dof in (f"{root}:tx", f"{root}:ty",
                                                                                          f"{root}:tz"):
                reason = _flight_reason(dof, keyed, result, stage, fps)
            elif k.hard:
                reason = "a hard key the solver could not meet together with the momentum rules and contacts"
            else:
                reason = ("a soft key: the solver weighs it against the momentum rules, contacts and the other keys "
                          "(make it hard to insist)")
            out.append({"frame": k.frame, "dof": dof, "keyed": keyed, "result": result, "off": off, "unit": unit,
                        "hard": k.hard, "reason": reason})
    return out


def describe(miss: dict) -> str:
    """One line a person reads: 'frame 33 pelvis:ty: keyed 1.50 m, got 1.31 m (19 cm off): why'."""
    if miss["unit"] == "m":
        what = f"keyed {miss['keyed']:.2f} m, got {miss['result']:.2f} m ({100 * miss['off']:.0f} cm off)"
    elif isinstance(miss["keyed"], list):
        what = f"{miss['off']:.0f} deg from the keyed rotation"
    else:
        what = (f"keyed {math.degrees(miss['keyed']):.0f} deg, got {math.degrees(miss['result']):.0f} deg "
                f"({miss['off']:.0f} deg off)")
    return f"frame {miss['frame']} {miss['dof']}: {what}: {miss['reason']}"
