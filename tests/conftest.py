import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
MOCAP = ROOT.parent / "shared" / "mocap"


def mocap_files():
    return sorted(MOCAP.glob("*.bvh")) if MOCAP.is_dir() else []


def manifest():
    return {m["file"]: m for m in json.loads((MOCAP / "manifest.json").read_text())}


needs_mocap = pytest.mark.skipif(not mocap_files(), reason=f"shared mocap clips not found at {MOCAP}")


def mocap_params():
    files = mocap_files()
    if not files:
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"shared mocap clips not found at {MOCAP}"))]
    return [pytest.param(f, id=f.stem) for f in files]


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_q(ch, rng, T, spread=0.6):
    """Random poses: quaternions random (not normalized), Euler angles within +-spread."""
    q = np.tile(ch.default_q(), (T, 1))
    q += rng.normal(scale=spread, size=q.shape)
    return q
