"""Kinematics and momentum: agreement with MuJoCo, conservation in free flight, gradients."""
import mujoco
import numpy as np
import pytest
import torch

from conftest import needs_mocap, random_q
from sketchmotion.character import PRESETS, preset
from sketchmotion.io.mjcf import character_to_mjcf, from_mujoco, to_mujoco
from sketchmotion.kinematics import (center_of_mass, forward_kinematics, mass_displacement, momentum,
                                     motion_interval_momentum, motion_momentum)


def mujoco_quantities(ch, model, data, q, qdot):
    qpos, qvel = to_mujoco(ch, model, q, qdot)
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(model, data)
    mujoco.mj_subtreeVel(model, data)
    return data.subtree_com[0].copy(), data.subtree_linvel[0].copy(), data.subtree_angmom[0].copy()


def rel_err(a, b):
    return np.abs(a - b).max() / max(np.abs(b).max(), 1e-12)


def assert_agrees_with_mujoco(ch, q, qd):
    """COM, COM velocity, linear and angular momentum of poses q and velocities qd (T, n) equal
    MuJoCo's on the exported MJCF to 1e-9 relative, and so do the masses."""
    model = mujoco.MjModel.from_xml_string(character_to_mjcf(ch))
    data = mujoco.MjData(model)
    assert model.nq == ch.n_dofs
    assert model.body_subtreemass[0] == pytest.approx(ch.total_mass, rel=1e-12)
    m = momentum(ch, torch.tensor(q), torch.tensor(qd))
    for t in range(len(q)):
        C, V, L = mujoco_quantities(ch, model, data, q[t], qd[t])
        assert rel_err(m.com[t].numpy(), C) < 1e-9
        assert rel_err(m.com_velocity[t].numpy(), V) < 1e-9
        assert rel_err(m.angular[t].numpy(), L) < 1e-9
        assert rel_err(m.linear[t].numpy(), ch.total_mass * V) < 1e-9


@pytest.mark.parametrize("name", PRESETS)
def test_random_poses_agree_with_mujoco(name, rng):
    ch = preset(name)
    q = random_q(ch, rng, 8)
    assert_agrees_with_mujoco(ch, q, rng.normal(size=q.shape) * 2.0)


@pytest.mark.parametrize("name", PRESETS)
def test_random_motions_agree_with_mujoco(name, rng):
    """Smooth random trajectories q(t) = q0 + a sin(w t + phi), with their exact derivatives."""
    ch = preset(name)
    n = ch.n_dofs
    a, w, phi = rng.normal(scale=0.5, size=n), rng.uniform(1, 6, n), rng.uniform(0, 6, n)
    t = np.linspace(0, 1, 6)[:, None]
    assert_agrees_with_mujoco(ch, ch.default_q() + a * np.sin(w * t + phi), a * w * np.cos(w * t + phi))


def test_world_transforms_match_mujoco_bodies(rng):
    ch = preset("adult-male")
    model = mujoco.MjModel.from_xml_string(character_to_mjcf(ch))
    data = mujoco.MjData(model)
    q = random_q(ch, rng, 1)[0]
    data.qpos[:] = to_mujoco(ch, model, q)[0]
    mujoco.mj_kinematics(model, data)
    fk = forward_kinematics(ch, torch.tensor(q[None]))
    for i, b in enumerate(ch.bodies):
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b.name)
        np.testing.assert_allclose(fk.p[0, i].numpy(), data.xpos[bid], atol=1e-12)
        np.testing.assert_allclose(fk.R[0, i].numpy(), data.xmat[bid].reshape(3, 3), atol=1e-12)


def _free_flight(ch, h, seconds, rng_seed=3):
    """Integrate a free-flying character (no gravity, no contact, no limits) with RK4."""
    model = mujoco.MjModel.from_xml_string(character_to_mjcf(ch, floor=False))
    model.opt.gravity[:] = 0
    model.opt.timestep = h
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_LIMIT
    data = mujoco.MjData(model)
    r = np.random.default_rng(rng_seed)
    data.qpos[:] = to_mujoco(ch, model, ch.default_q() + np.r_[np.zeros(7), r.normal(scale=0.3, size=ch.n_dofs - 7)])[0]
    data.qvel[:] = r.normal(scale=1.5, size=model.nv)
    qs = []
    for _ in range(int(round(seconds / h)) + 1):
        qs.append(from_mujoco(ch, model, data.qpos))
        mujoco.mj_step(model, data)
    return np.array(qs)


def test_free_flight_conserves_angular_momentum_to_second_order():
    ch = preset("adult-male")
    drifts = []
    for h in (1 / 120, 1 / 240, 1 / 480):
        q = _free_flight(ch, h, 0.5)
        m = motion_momentum(ch, torch.tensor(q), 1 / h)
        L = m.angular.numpy()
        L_ref = L[len(L) // 2]
        drifts.append(np.abs(L - L_ref).max() / np.linalg.norm(L_ref))
        # with no gravity the COM moves on a straight line at constant velocity
        V = m.com_velocity.numpy()
        assert np.abs(V - V[len(V) // 2]).max() < 10 * drifts[-1] * max(np.linalg.norm(V[0]), 1e-3) + 1e-6
    ratios = [drifts[0] / drifts[1], drifts[1] / drifts[2]]
    assert drifts[-1] < 2e-4
    for r in ratios:   # halving h divides the error by about four: O(h^2)
        assert 3.0 < r < 5.0, (drifts, ratios)


def test_gradcheck_com_momentum_and_mass_displacement(rng):
    ch = preset("adult-male")
    q = torch.tensor(random_q(ch, rng, 2), requires_grad=True)
    qd = torch.tensor(rng.normal(size=(2, ch.n_dofs)), requires_grad=True)
    qb = torch.tensor(random_q(ch, rng, 2), requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: center_of_mass(ch, x), (q,))
    assert torch.autograd.gradcheck(lambda x, v: momentum(ch, x, v).angular, (q, qd))
    assert torch.autograd.gradcheck(lambda x, v: momentum(ch, x, v).linear, (q, qd))
    assert torch.autograd.gradcheck(lambda a, b: mass_displacement(ch, a, b), (q, qb))


def _point_cloud(ch):
    """Six point masses per body with the body's exact mass, COM and second moments."""
    pts, ms, owner = [], [], []
    for i, b in enumerate(ch.bodies):
        I = np.array(b.inertia)
        cov = 0.5 * np.trace(I) * np.eye(3) - I
        lam, V = np.linalg.eigh(cov)
        for k in range(3):
            a = np.sqrt(3 * max(lam[k], 0) / b.mass)
            for s in (1, -1):
                pts.append(np.array(b.com) + s * a * V[:, k])
                ms.append(b.mass / 6)
                owner.append(i)
    return np.array(pts), np.array(ms), np.array(owner)


def test_mass_displacement_matches_point_cloud(rng):
    ch = preset("child")
    qa, qb = random_q(ch, rng, 4), random_q(ch, rng, 4)
    D = mass_displacement(ch, torch.tensor(qa), torch.tensor(qb)).numpy()
    pts, ms, owner = _point_cloud(ch)
    fa, fb = forward_kinematics(ch, torch.tensor(qa)), forward_kinematics(ch, torch.tensor(qb))
    for t in range(4):
        xa = np.einsum("pij,pj->pi", fa.R[t, owner].numpy(), pts) + fa.p[t, owner].numpy()
        xb = np.einsum("pij,pj->pi", fb.R[t, owner].numpy(), pts) + fb.p[t, owner].numpy()
        assert D[t] == pytest.approx(np.sum(ms * np.sum((xa - xb) ** 2, axis=1)), rel=1e-10)


def _cloud_motion(ch, q):
    """The masses (P,) and world positions (T, P, 3) of :func:`_point_cloud` over poses q."""
    pts, ms, owner = _point_cloud(ch)
    fk = forward_kinematics(ch, torch.tensor(q))
    return ms, np.einsum("tpij,pj->tpi", fk.R[:, owner].numpy(), pts) + fk.p[:, owner].numpy()


def test_sampled_momentum_is_that_of_the_mass_moving_at_its_difference_velocities(rng):
    """motion_momentum (neighbour-frame products of the bodies' equivalent mass points) against
    a point cloud with the bodies' exact moments, each point differentiated in time on its own."""
    ch, fps, T = preset("adult-male"), 30.0, 7
    q = random_q(ch, rng, T)
    m = motion_momentum(ch, torch.tensor(q), fps)
    ms, x = _cloud_motion(ch, q)
    v = np.gradient(x, 1 / fps, axis=0, edge_order=2)      # central inside, (-3, 4, -1) / 2h at the ends
    M = ms.sum()
    C, V = np.einsum("p,tpi->ti", ms, x) / M, np.einsum("p,tpi->ti", ms, v) / M
    L = np.einsum("p,tpi->ti", ms, np.cross(x - C[:, None], v - V[:, None]))
    np.testing.assert_allclose(m.com.numpy(), C, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.com_velocity.numpy(), V, rtol=0, atol=1e-10 * np.abs(V).max())
    np.testing.assert_allclose(m.angular.numpy(), L, rtol=0, atol=1e-10 * np.abs(L).max())


def test_interval_momentum_is_that_of_the_mass_moving_straight_between_frames(rng):
    """interval_momentum against a point cloud with the bodies' exact moments, each point moving
    in a straight line from its place at frame t to its place at t + 1: the angular momentum
    about the moving COM is the same at every instant of the interval. Inside the motion, the
    per-frame central-difference momentum is the average of the two intervals around the frame."""
    ch, fps, T = preset("adult-male"), 30.0, 7
    q = random_q(ch, rng, T)
    m = motion_interval_momentum(ch, torch.tensor(q), fps)
    ms, x = _cloud_motion(ch, q)
    M, v = ms.sum(), (x[1:] - x[:-1]) * fps
    V = np.einsum("p,tpi->ti", ms, v) / M
    for s in (0.0, 0.3, 1.0):                                  # instants inside the interval
        xs = x[:-1] + s * (x[1:] - x[:-1])
        C = np.einsum("p,tpi->ti", ms, xs) / M
        L = np.einsum("p,tpi->ti", ms, np.cross(xs - C[:, None], v - V[:, None]))
        np.testing.assert_allclose(m.angular.numpy(), L, rtol=0, atol=1e-10 * np.abs(L).max())
    np.testing.assert_allclose(m.linear.numpy(), M * V, rtol=0, atol=1e-10 * M * np.abs(V).max())
    np.testing.assert_allclose(m.com.numpy(), np.einsum("p,tpi->ti", ms, 0.5 * (x[1:] + x[:-1])) / M, atol=1e-12)
    c = motion_momentum(ch, torch.tensor(q), fps)
    for a, b in ((c.angular, m.angular), (c.linear, m.linear)):
        a, b = a.numpy(), b.numpy()
        np.testing.assert_allclose(a[1:-1], 0.5 * (b[:-1] + b[1:]), rtol=0, atol=1e-10 * np.abs(b).max())


def test_dual_constants_give_the_same_values_and_tangents():
    from sketchmotion.kinematics.dual import constant
    x, c = torch.randn(5, 3, dtype=torch.float64), torch.randn(3, dtype=torch.float64)
    f_plain = lambda a: (a * c - c) * 2.0  # noqa: E731
    f_dual = lambda a: (a * constant(c, a) - constant(c, a)) * constant(2.0, a)  # noqa: E731
    V = torch.randn(4, 5, 3, dtype=torch.float64)
    for f in (f_plain, f_dual):
        y, dy = torch.func.vmap(lambda v: torch.func.jvp(f, (x,), (v,)), out_dims=(None, 0))(V)
        if f is f_plain:
            y0, dy0 = y, dy
    assert torch.equal(y, y0) and torch.equal(dy, dy0)
    assert torch.equal(constant(c, x), c)
    g, = torch.autograd.grad(f_dual(x.requires_grad_()).sum(), x)
    assert torch.allclose(g, 2 * c.expand(5, 3))


def test_mass_displacement_of_a_translation_and_of_nothing(rng):
    ch = preset("adult-female")
    q = random_q(ch, rng, 3)
    q2 = q.copy()
    q2[:, :3] += [0.3, -0.1, 0.2]
    D = mass_displacement(ch, torch.tensor(q), torch.tensor(q2)).numpy()
    np.testing.assert_allclose(D, ch.total_mass * 0.14, rtol=1e-12)
    assert np.abs(mass_displacement(ch, torch.tensor(q), torch.tensor(q)).numpy()).max() < 1e-12


def test_quaternion_sign_flips_do_not_create_velocity():
    ch = preset("adult-male")
    q = np.tile(ch.default_q(), (5, 1))
    q[2, 3:7] *= -1    # the same pose, the other quaternion sign
    m = motion_momentum(ch, torch.tensor(q), 30.0)
    assert np.abs(m.angular.numpy()).max() < 1e-12 and np.abs(m.linear.numpy()).max() < 1e-12


def test_bad_shapes_raise():
    ch = preset("adult-male")
    with pytest.raises(ValueError, match=r"\(T, 51\)"):
        forward_kinematics(ch, torch.zeros(3, 50, dtype=torch.float64))


def test_time_derivative_is_exact_for_quadratics_and_differentiable():
    from sketchmotion.kinematics import time_derivative
    t = np.arange(9) / 30.0
    x = torch.tensor(np.stack([1 + 2 * t - 4.9 * t ** 2, 3 * t ** 2], axis=1))
    np.testing.assert_allclose(time_derivative(x, 30.0).numpy(), np.stack([2 - 9.8 * t, 6 * t], axis=1), atol=1e-12)
    y = torch.randn(6, 2, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a: time_derivative(a, 30.0), (y,))
    assert torch.autograd.gradgradcheck(lambda a: time_derivative(a, 30.0) ** 2, (y,))
    with pytest.raises(ValueError, match="at least 3 frames"):
        time_derivative(torch.zeros(2, 3, dtype=torch.float64), 30.0)


@needs_mocap
@pytest.mark.parametrize("clip", ["cmu_01_01_forward_jumps", "bandai1_run_normal_001", "sfu_0005_Jogging001"])
def test_bvh_built_characters_agree_with_mujoco(clip, rng):
    from conftest import MOCAP
    from sketchmotion.io.bvh import load_bvh
    ch = load_bvh(MOCAP / f"{clip}.bvh").character
    q = random_q(ch, rng, 4, spread=0.4)
    assert_agrees_with_mujoco(ch, q, rng.normal(size=q.shape))


def test_kinematics_take_numpy_poses_and_refuse_a_frame_rate_that_is_not_one(rng):
    """A numpy q (as Motion.q is) gives the tensor's transforms (it was a TypeError from inside
    torch); momentum at fps <= 0 is refused (it returned infinities)."""
    ch = preset("adult-male")
    q = random_q(ch, rng, 4)
    np.testing.assert_array_equal(forward_kinematics(ch, q).p.numpy(), forward_kinematics(ch, torch.as_tensor(q)).p.numpy())
    for f in (motion_momentum, motion_interval_momentum):
        for fps in (0.0, -30.0, float("nan"), True):
            with pytest.raises(ValueError, match="fps must be a positive number"):
                f(ch, torch.as_tensor(q), fps)
        f(ch, torch.as_tensor(q), np.int64(30))


def test_centre_of_pressure_agrees_with_mujoco_inverse_dynamics(rng):
    """The centre of pressure that the momentum's change needs (kinematics/pressure.py, from the
    interval momenta's second differences) is where MuJoCo's inverse dynamics puts the line of
    the external force: mj_inverse gives the wrench on the free root (qfrc_inverse[:6], gravity
    accounted for) that the motion needs, and the floor point about which it has no horizontal
    moment is the centre of pressure. The motion moves the root's place and every Euler joint
    quadratically in time (exact velocities and accelerations for MuJoCo), sampled at 2000 fps
    (the differences' error is O(h^2))."""
    from sketchmotion.kinematics.pressure import pressure_centre
    from sketchmotion.io.mjcf import character_to_mjcf
    ch = preset("adult-male")
    model = mujoco.MjModel.from_xml_string(character_to_mjcf(ch, floor=False))
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT      # no joint-limit forces either
    data = mujoco.MjData(model)
    moving = [0, 1, 2] + [i for i, name in enumerate(ch.dof_names) if name.split(":")[1].startswith("r")]
    q0, v, a = ch.default_q(), np.zeros(ch.n_dofs), np.zeros(ch.n_dofs)
    q0[moving[3:]] += rng.uniform(-0.3, 0.3, len(moving) - 3)
    v[moving], a[moving] = rng.normal(scale=0.5, size=len(moving)), rng.normal(scale=20.0, size=len(moving))
    v[:3], a[:3] = (0.3, 0.2, 1.0), (0.5, 3.0, -2.0)          # the root: forward, braking, pushed up
    fps = 2000.0
    t = (np.arange(5) - 2) / fps
    q = q0 + t[:, None] * v + 0.5 * t[:, None] ** 2 * a
    cop, F = pressure_centre(ch, q, fps, floor=0.0)
    data.qpos[:], data.qvel[:] = to_mujoco(ch, model, q0, v)
    data.qacc[:] = to_mujoco(ch, model, q0, a)[1]
    mujoco.mj_inverse(model, data)
    f, tau = data.qfrc_inverse[:3], data.qfrc_inverse[3:6]   # the root's rotation is the identity: world axes
    p = data.qpos[:3]
    assert np.abs(F[2] - f).max() < 1e-6 * np.abs(f).max()               # measured 1e-7
    dz, dx = (tau[0] + p[1] * f[2]) / f[1], (p[1] * f[0] - tau[2]) / f[1]
    assert np.abs(cop[2] - [p[0] - dx, 0.0, p[2] - dz]).max() < 1e-6          # m (2e-8; the torque moves it 2.7 cm)
    assert np.isnan(cop[[0, -1]]).all()                                      # no difference at the ends
    # the problem's centre-of-pressure rows (problem/terms.py: pressure_rows) from the same
    # wrench: dP/dt = f + M g, the torque about the COM, a box whose low sides (x_lo, z_lo) are 0:
    # rows 0 and 2 over row 4 (F_y / M g) are the centre's x and z
    from sketchmotion.problem.terms import GRAVITY, pressure_rows
    C = center_of_mass(ch, torch.tensor(q0[None])).numpy()[0]
    Mg = -GRAVITY[1] * ch.total_mass
    tau_c = tau + np.cross(p - C, f)
    rows = pressure_rows(C, f + ch.total_mass * GRAVITY, tau_c, (0.0, 1.0, 0.0, 1.0), 0.0, Mg)
    assert abs(rows[4] - f[1] / Mg) < 1e-12
    assert np.abs(np.array([rows[0], rows[2]]) / rows[4] - [p[0] - dx, p[2] - dz]).max() < 1e-9
    assert abs((rows[0] + rows[1]) / rows[4] - 1.0) < 1e-12                 # x_lo and x_hi sides sum to the width


def test_pressure_outside_the_supporting_soles():
    """Standing still, the centre of pressure is under the COM: inside the feet (0), and as far
    behind a box of the toes alone as the COM is behind the toes' nearest point."""
    from sketchmotion.kinematics.pressure import pressure_outside
    from sketchmotion.character.geometry import sole_points
    ch = preset("adult-male")
    q = np.tile(ch.default_q(), (5, 1))
    feet = [(ch.body_index(b), sole_points(ch.bodies[ch.body_index(b)]), range(5)) for b in ch.bodies_of("foot", "toes")]
    out = pressure_outside(ch, q, 30.0, feet)
    assert np.isnan(out[[0, -1]]).all() and np.all(out[1:-1] == 0.0)
    toes = [h for h in feet if ch.bodies[h[0]].segment == "toes"]
    fk = forward_kinematics(ch, torch.tensor(q))
    front = min(float((sole_points(ch.bodies[b]) @ fk.R[0, b].numpy().T + fk.p[0, b].numpy())[:, 2].min()) for b, _, _ in toes)
    C = center_of_mass(ch, torch.tensor(q)).numpy()
    assert front > C[0, 2] + 0.05
    np.testing.assert_allclose(pressure_outside(ch, q, 30.0, toes)[1:-1], front - C[0, 2], atol=1e-9)
    assert np.isnan(pressure_outside(ch, q, 30.0, [])).all()                 # nothing supports
