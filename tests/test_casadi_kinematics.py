"""The CasADi twin of the kinematics equals the torch kinematics (same tables, two backends)."""
import numpy as np
import pytest
import torch

from conftest import random_q
from sketchmotion.character import PRESETS, preset
from sketchmotion.kinematics import forward_kinematics, mass_displacement, momentum
from sketchmotion.kinematics.casadi_twin import casadi_fk, casadi_mass_displacement, casadi_momentum


def rel(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)


@pytest.mark.parametrize("name", PRESETS)
def test_casadi_equals_torch_on_random_poses(name, rng):
    ch = preset(name)
    q = random_q(ch, rng, 6)
    qd = rng.normal(size=q.shape)
    qb = random_q(ch, rng, 6)
    with torch.no_grad():
        fk = forward_kinematics(ch, torch.tensor(q))
        m = momentum(ch, torch.tensor(q), torch.tensor(qd))
        D = mass_displacement(ch, torch.tensor(q), torch.tensor(qb)).numpy()
    R, p = casadi_fk(ch, q)
    assert rel(R, fk.R.numpy()) < 1e-10 and rel(p, fk.p.numpy()) < 1e-10
    cm = casadi_momentum(ch, q, qd)
    for key, ref in (("com", m.com), ("com_velocity", m.com_velocity), ("linear", m.linear),
                     ("angular", m.angular)):
        assert rel(cm[key], ref.numpy()) < 1e-10, key
    assert rel(casadi_mass_displacement(ch, q, qb), D) < 1e-10
