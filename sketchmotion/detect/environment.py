"""What the detected contacts rest on, as data: the floor, raised horizontal planes (a step, a
box) and bars (lines in world space that hands grip)."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

# contacts within this of one another's surface height (m) rest on one plane
SAME_PLANE = 0.01


@dataclass(frozen=True)
class Plane:
    """A horizontal supporting plane at ``height`` (m), normal up; ``contacts`` (body, first,
    last) rest on it, ``point`` the mean of their world points."""
    height: float
    point: tuple[float, float, float]
    contacts: tuple[tuple[str, int, int], ...]
    normal: tuple[float, float, float] = (0.0, 1.0, 0.0)


@dataclass(frozen=True)
class Bar:
    """A bar gripped over frames ``first..last`` by ``bodies``: the line through ``point`` along
    ``direction`` (unit; through both hands' longest grips, or the one grip's own axis);
    ``contacts`` (body, first, last) are the grips on it."""
    point: tuple[float, float, float]
    direction: tuple[float, float, float]
    first: int
    last: int
    bodies: tuple[str, ...]
    contacts: tuple[tuple[str, int, int], ...] = ()


@dataclass(frozen=True)
class Environment:
    floor: float | None
    planes: tuple[Plane, ...]
    bars: tuple[Bar, ...]

    def to_dict(self) -> dict:
        return {"floor": self.floor, "planes": [asdict(p) for p in self.planes], "bars": [asdict(b) for b in self.bars]}


def environment(detection) -> Environment:
    """The planes and bars that ``detection``'s supporting contacts rest on."""
    support = [c for c in detection.contacts if c.support]
    planes: list[list] = []
    for c in sorted((c for c in support if c.surface is not None), key=lambda c: c.surface):
        if planes and c.surface - planes[-1][0].surface <= SAME_PLANE:
            planes[-1].append(c)
        else:
            planes.append([c])
    out_planes = tuple(Plane(float(np.mean([c.surface for c in g])),
                             tuple(map(float, np.mean([c.world_point for c in g], axis=0))),
                             tuple((c.body, c.first, c.last) for c in g)) for g in planes)
    bars = []
    for s in detection.stages:
        if s.kind != "bar":
            continue
        grips = [c for c in support if c.surface is None and c.first <= s.last and c.last >= s.first]
        if not grips:
            continue
        by_body = {}
        for c in grips:                       # each hand's longest grip in the stage
            if c.body not in by_body or c.last - c.first > by_body[c.body].last - by_body[c.body].first:
                by_body[c.body] = c
        pts = np.array([c.world_point for c in by_body.values()])
        if len(pts) >= 2:
            d = pts[-1] - pts[0]
        else:
            c = next(iter(by_body.values()))
            d = np.asarray(c.world_axis if c.world_axis is not None else (1.0, 0.0, 0.0), float)
        d = d / np.linalg.norm(d)
        bars.append(Bar(tuple(map(float, pts.mean(axis=0))), tuple(map(float, d)), s.first, s.last,
                        tuple(sorted(by_body)), tuple((c.body, c.first, c.last) for c in grips)))
    return Environment(detection.params.get("ground"), out_planes, tuple(bars))
