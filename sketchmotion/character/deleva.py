"""de Leva (1996) segment inertia parameters, scaled to a body height and weight.

de Leva P. (1996). Adjustments to Zatsiorsky-Seluyanov's segment inertia parameters.
Journal of Biomechanics 29(9):1223-1230, Table 4. The numbers are in ``data/de_leva_1996.csv``.

Axis convention for the radii of gyration (de Leva's own wording is ambiguous, see
``shared/reference/README.md``): ``r_sag`` is about the medio-lateral axis (rotation in the
sagittal plane, our X), ``r_trans`` about the antero-posterior axis (rotation in the frontal
plane, our Z for limbs), ``r_long`` about the segment's long axis.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

REFERENCE_SUBJECT = {"male": (1.741, 73.0), "female": (1.735, 61.9)}  # (height m, mass kg)


@dataclass(frozen=True)
class Segment:
    name: str
    sex: str
    mass_fraction: float
    com_fraction: float      # from the proximal (cranial for head/trunk, heel for foot) end
    r_sag: float
    r_trans: float
    r_long: float
    length: float            # reference subject's mean length (m)


@lru_cache(maxsize=None)
def table() -> dict[tuple[str, str], Segment]:
    """All rows of de Leva's Table 4, keyed by (segment, sex)."""
    text = resources.files(__package__).joinpath("data/de_leva_1996.csv").read_text()
    rows = csv.DictReader(line for line in text.splitlines() if not line.startswith("#"))
    out = {}
    for r in rows:
        out[(r["segment"], r["sex"])] = Segment(
            r["segment"], r["sex"], float(r["mass_fraction"]), float(r["com_fraction"]),
            float(r["radius_gyration_sagittal"]), float(r["radius_gyration_transverse"]),
            float(r["radius_gyration_longitudinal"]), float(r["mean_length_m"]))
    return out


def segment(name: str, sex: str) -> Segment:
    try:
        return table()[(name, sex)]
    except KeyError:
        raise KeyError(f"de Leva table has no segment {name!r} for sex {sex!r}") from None


def inertia_diag(mass: float, length: float, seg: Segment, long_axis: str = "y") -> np.ndarray:
    """Principal inertia (kg m^2) as a 3x3 matrix in body axes, long axis 'y' or 'z'."""
    i_sag = mass * (seg.r_sag * length) ** 2
    i_trans = mass * (seg.r_trans * length) ** 2
    i_long = mass * (seg.r_long * length) ** 2
    if long_axis == "y":
        return np.diag([i_sag, i_long, i_trans])
    if long_axis == "z":
        return np.diag([i_sag, i_trans, i_long])
    raise ValueError(f"long_axis must be 'y' or 'z', got {long_axis!r}")


def box_inertia(mass: float, half: np.ndarray) -> np.ndarray:
    """Inertia about the centre of a uniform box with half extents ``half``."""
    a, b, c = (2 * np.asarray(half, dtype=float)) ** 2
    return mass / 12.0 * np.diag([b + c, a + c, a + b])


def shift_inertia(I: np.ndarray, mass: float, d: np.ndarray) -> np.ndarray:
    """Parallel-axis theorem: inertia about a point displaced by ``d`` from the COM."""
    d = np.asarray(d, dtype=float)
    return I + mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
