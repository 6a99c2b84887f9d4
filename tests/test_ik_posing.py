"""IK from mass points and the transition-pose editor."""
import numpy as np
import pytest

from pose_prior import PosePrior, PoseStore
from sketchmotion.detect import detect
from sketchmotion.ik import solve_mass_point_ik
from sketchmotion.posing import TransitionEditor
from sketchmotion.transitions import support_contacts, transitions
from test_transitions_prior import ballistic_jump

SHIFT = np.array([[0, -0.03, 0], [0.03, -0.02, 0], [0.0, 0.05, 0.0]])   # crouch, lean, arms up


def _frame(x):
    return np.stack([x, [0, 1, 0], np.cross(x, [0, 1, 0])])


@pytest.mark.parametrize("name", ["broad-jump", "twist-jumps"])
def test_ik_meets_the_priors_targets_on_every_transition_of_the_examples(name, tmp_path):
    """The seed prior's suggestions for the examples' takeoffs and landings are met within 1 cm,
    with the support points held and no sole below the floor (the takeoff may rise on the toes).
    Measured: at most 0.48 cm, supports 0.01 mm, penetration 0.01 mm."""
    pytest.importorskip("pybullet_data", reason="pybullet (DeepMimic clips) is not installed")
    from sketchmotion.posing import apply_suggestions
    from sketchmotion.prior import default_prior
    from sketchmotion.synthesis import resolve_sketch
    prior = default_prior(tmp_path / "seed.sqlite")
    sk = resolve_sketch(name)
    m = sk.interpolate()
    det = detect(m, parts=list(sk.parts), ground=0.0)
    editors = [TransitionEditor(m, det, tr, prior) for tr in transitions(m, det)]
    requests = [(ed, pose) for ed in editors for pose in ("takeoff", "landing")]
    assert len(requests) == (2 if name == "broad-jump" else 4)
    for (ed, pose), res in zip(requests, apply_suggestions(requests)):
        assert res.mass_point_error < 0.01, (ed.frames, pose, res)
        assert res.support_error < 1e-3 and res.penetration < 1e-3, (ed.frames, pose, res)


def test_ik_meets_mass_points_within_1cm_on_every_deepmimic_transition():
    pytest.importorskip("pybullet_data", reason="pybullet (DeepMimic clips) is not installed")
    from sketchmotion.io.deepmimic import clip_paths, load_deepmimic
    count = 0
    for name in ("jump", "spin", "backflip", "kick", "spinkick", "run", "cartwheel"):
        m = load_deepmimic(clip_paths()[name])
        det = detect(m)
        for tr in transitions(m, det):
            for k, t in enumerate((tr.takeoff, tr.landing)):
                sup = [(c.body, np.array(c.local_point)) for c in support_contacts(det, t)]
                res = solve_mass_point_ik(m.character, tr.mass_points[k] + SHIFT, tr.support[k], _frame(tr.heading[k]),
                                          m.q[t], support_points=sup)
                assert res.mass_point_error < 0.01, (name, t, res)
                assert res.support_error < 0.005
                count += 1
    assert count >= 20


def test_editor_moves_points_and_accepts_into_the_store(tmp_path):
    m = ballistic_jump()
    det = detect(m, ground=0.0)
    (tr,) = transitions(m, det)
    store = PoseStore(tmp_path / "p.sqlite")
    prior = PosePrior(store)
    ed = TransitionEditor(m, det, tr, prior)
    assert ed.suggestion is None                                  # an empty prior suggests nothing
    np.testing.assert_allclose(ed.mass_points("takeoff"), tr.mass_points[0], atol=1e-9)
    before = ed.mass_points("takeoff")
    res = ed.move_mass_point("takeoff", "arms", [0.1, 0.15, 0.0])  # arms forward and up
    after = ed.mass_points("takeoff")
    assert res.mass_point_error < 0.01 and res.support_error < 0.005
    np.testing.assert_allclose(after[2] - before[2], [0.1, 0.15, 0.0], atol=0.01)
    np.testing.assert_allclose(after[:2], before[:2], atol=0.01)      # the other two stay put
    shoulder = m.character.q_start[m.character.body_index("l_upper_arm")]
    assert not np.allclose(ed.poses[0][shoulder:shoulder + 4], m.q[tr.takeoff][shoulder:shoulder + 4], atol=0.05)
    i = ed.accept()
    assert store.counts() == {"user": 1} and len(prior) == 1
    ex = store.get(i)
    np.testing.assert_allclose(ex.mass_points[0], after, atol=1e-9)
    ed2 = TransitionEditor(m, det, tr, prior)                     # now the prior suggests the accepted pose
    assert ed2.suggestion.neighbours == (i,)
    np.testing.assert_allclose(ed2.targets[0], after, atol=1e-9)
    with pytest.raises(ValueError):
        ed.set_pose("takeoff", np.zeros(3))
    with pytest.raises(ValueError):
        ed.set_similarity(-1)
    # the widgets' calls with a wrong name or shape: a message naming what is expected (they were
    # KeyError 'takeof', "'hands' is not in tuple", numpy's broadcast error, a TypeError)
    for call, msg in ((lambda: ed.mass_points("takeof"), "pose must be 'takeoff' or 'landing'"),
                      (lambda: ed.move_mass_point("takeoff", "hands", [0, 0, 0]), "point must be one of lower_body"),
                      (lambda: ed.move_mass_point("takeoff", "arms", [0.1, 0.2]), "delta must be 3 finite numbers"),
                      (lambda: ed.move_mass_points("landing", np.full((3, 3), np.nan)), "deltas must be 3 x 3 finite"),
                      (lambda: ed.set_pose("middle", m.q[0]), "pose must be"),
                      (lambda: ed.set_similarity("high"), "similarity weight must be >= 0")):
        with pytest.raises(ValueError, match=msg):
            call()
    assert store.counts() == {"user": 1}                          # nothing half-done reached the store
    store.close()


def _standing_setup(ch):
    """Support points (feet's lowest surface samples), support centre and heading frame of the
    zero pose."""
    from sketchmotion.character.geometry import surface_samples
    from sketchmotion.kinematics import forward_kinematics
    from sketchmotion.transitions import _frame, facing
    import torch
    q = ch.default_q()
    fk = forward_kinematics(ch, torch.tensor(q[None]))
    R, p = fk.R.numpy()[0], fk.p.numpy()[0]
    pts, world = [], []
    for name in ch.bodies_of("foot", "toes"):
        i = ch.body_index(name)
        s = surface_samples(ch.bodies[i])
        w = s @ R[i].T + p[i]
        j = int(np.argmin(w[:, 1]))
        pts.append((name, s[j]))
        world.append(w[j])
    return pts, np.mean(world, axis=0), _frame(facing(ch, q[None])[0])


def test_equation_7_brings_adult_poses_within_the_childs_reach():
    from pose_prior import rescale
    from sketchmotion import preset
    from sketchmotion.transitions import default_mass_points, group_coms
    m = ballistic_jump()
    det = detect(m, ground=0.0)
    (tr,) = transitions(m, det)
    adult, child = m.character, preset("child")
    # a pose the adult can really take (feet held): its IK answer to a crouch-lean-arms-up
    # request (which the adult meets only to ~2 cm), measured back as mass points
    sup, centre, frame = _standing_setup(adult)
    crouch = solve_mass_point_ik(adult, tr.mass_points[0] + SHIFT, centre, frame, adult.default_q(), support_points=sup)
    learned = (group_coms(adult, crouch.q[None])[0] - centre) @ frame.T
    da, dc = default_mass_points(adult), default_mass_points(child)
    np.testing.assert_allclose(rescale(learned, da, da), learned)     # identity for equal skeletons
    scaled = rescale(learned, da, dc)
    sup, centre, frame = _standing_setup(child)
    fit = solve_mass_point_ik(child, scaled, centre, frame, child.default_q(), support_points=sup)
    assert fit.mass_point_error < 0.01 and fit.support_error < 0.005   # within the child's reach
    raw = solve_mass_point_ik(child, learned, centre, frame, child.default_q(), support_points=sup)
    assert raw.mass_point_error > 0.1                                 # the adult's own numbers are not


def test_prior_rescales_neighbours_to_the_target_skeleton():
    from sketchmotion import preset
    from sketchmotion.transitions import default_mass_points
    from pose_prior import rescale
    da, dc = default_mass_points(preset("adult-male")), default_mass_points(preset("child"))
    rng = np.random.default_rng(3)
    X = rng.random((5, 11))
    Y = da[None, None] + rng.normal(scale=0.05, size=(5, 2, 3, 3))
    pr = PosePrior(None)
    pr.add_arrays(X, Y, np.repeat(da[None], 5, axis=0))
    s = pr.suggest(X[2], k=1, default=dc)
    np.testing.assert_allclose(s.mass_points, rescale(Y[2], da, dc), atol=1e-9)
    np.testing.assert_allclose(pr.suggest(X[2], k=1).mass_points, Y[2], atol=1e-9)


@pytest.mark.parametrize("name", ["adult-male", "stiff-knee", "three-legged"])
def test_geometric_jacobians_equal_autodiff(name):
    """IK's Jacobians from joint axes (cross products, no autodiff) equal torch's reverse mode
    through the forward kinematics and the retraction, at random poses of each skeleton."""
    import torch
    from torch.func import jacrev
    from sketchmotion import preset
    from sketchmotion.ik import _moment_jacobian, _Tangent
    from sketchmotion.kinematics import body_coms, forward_kinematics
    ch = preset(name)
    tg = _Tangent(ch)
    rng = np.random.default_rng(5)
    q = torch.as_tensor(ch.default_q()[None] + rng.normal(scale=0.4, size=(2, ch.n_dofs)))
    zero = torch.zeros(2, tg.nv, dtype=torch.float64)
    anc = torch.as_tensor(ch.ancestry[:, tg.body.numpy()], dtype=torch.float64)
    wts = torch.as_tensor(rng.random((2, ch.n_bodies)))              # two weighted COM sums
    bodies = torch.as_tensor([ch.n_bodies - 1, ch.n_bodies // 2])
    local = torch.as_tensor(rng.normal(scale=0.1, size=(2, 3)))

    def sums(qq):
        return torch.einsum("kb,pbi->pki", wts, body_coms(ch, forward_kinematics(ch, qq)))

    def points(qq):
        fk = forward_kinematics(ch, qq)
        return torch.einsum("pkij,kj->pki", fk.R[:, bodies], local) + fk.p[:, bodies]

    fk = forward_kinematics(ch, q)
    W, O = tg.axes(q, fk)
    m = wts @ anc
    M = torch.einsum("kb,bc,pbi->pkci", wts, anc, body_coms(ch, fk))
    auto = jacrev(lambda d: sums(tg.retract(q, d)).sum(0))(zero).permute(2, 0, 1, 3)      # (P, K, 3, nv)
    np.testing.assert_allclose(_moment_jacobian(W, O, tg.is_trans, m[None], M).numpy(), auto.numpy(), atol=1e-12)
    ma = anc[bodies][None]
    auto = jacrev(lambda d: points(tg.retract(q, d)).sum(0))(zero).permute(2, 0, 1, 3)
    got = _moment_jacobian(W, O, tg.is_trans, ma, ma[..., None] * points(q)[:, :, None])
    np.testing.assert_allclose(got.numpy(), auto.numpy(), atol=1e-12)
    auto = jacrev(lambda d: tg.retract(q, d).sum(0))(zero).permute(1, 0, 2)
    np.testing.assert_allclose(tg.retract_jacobian(q).numpy(), auto.numpy(), atol=1e-12)
    # the bodies' equivalent mass points, whose differences measure the mass displacement
    from sketchmotion.ik import _MassPoints
    mp = _MassPoints(ch, anc)
    auto = jacrev(lambda d: mp.points(forward_kinematics(ch, tg.retract(q, d)).X).reshape(2, -1, 3).sum(0))(zero)
    np.testing.assert_allclose(mp.jacobian(W, O, tg.is_trans, fk.X).numpy(), auto.permute(2, 0, 1, 3).numpy(), atol=1e-12)


def test_ik_keeps_every_joint_within_its_limits_and_measures_closeness_by_mass_displacement():
    """A target out of the spine's reach (upper body pulled 40 cm forward and down): the IK
    answer keeps the Euler angles within their bounds and every ball joint within its max_angle
    (the spine ends on its cones, not past them). The closeness to the reference pose it weighs
    is the mass displacement between the poses (the squared differences of the bodies'
    equivalent mass points)."""
    import torch
    from sketchmotion.ik import _MassPoints
    from sketchmotion.kinematics import forward_kinematics, mass_displacement
    m = ballistic_jump()
    ch = m.character
    sup, centre, frame = _standing_setup(ch)
    tgt = np.array([[0.0, 0.65, 0.0], [0.4, 1.0, 0.0], [0.4, 0.9, 0.0]])
    res = solve_mass_point_ik(ch, tgt, centre, frame, ch.default_q(), support_points=sup)
    lo, hi = ch.dof_bounds()
    assert np.all(res.q >= lo - 1e-12) and np.all(res.q <= hi + 1e-12)
    cols, max_angles = ch.ball_limits()
    angle = 2 * np.arccos(np.clip(np.abs(res.q[cols]), 0, 1))
    assert np.all(angle <= max_angles + 1e-9) and np.any(angle >= max_angles - 1e-6)
    anc = torch.as_tensor(ch.ancestry, dtype=torch.float64)
    qs = torch.tensor(np.stack([res.q, ch.default_q()]))
    Y = _MassPoints(ch, anc).points(forward_kinematics(ch, qs).X)
    assert float(((Y[0] - Y[1]) ** 2).sum()) == pytest.approx(float(mass_displacement(ch, qs[:1], qs[1:])[0]), rel=1e-10)


def test_retargeting_carries_segment_orientations_across_skeletons():
    """A DeepMimic takeoff and landing on the adult: the same knee and hip flexion (joint
    positions only), facing as the reference pose does, feet where the reference's are; the
    adult's own pose carried to itself comes back unchanged."""
    pytest.importorskip("pybullet_data", reason="pybullet (DeepMimic clips) is not installed")
    import torch
    from sketchmotion import preset
    from sketchmotion.io.deepmimic import clip_paths, load_deepmimic
    from sketchmotion.kinematics import forward_kinematics
    from sketchmotion.retarget import retarget_pose
    from sketchmotion.transitions import facing, leg_flexion
    src = load_deepmimic(clip_paths()["jump"])
    adult = preset("adult-male")
    ref = adult.default_q()
    ref[3:7] = [np.cos(0.3), 0.0, np.sin(0.3), 0.0]                    # the reference turned 34 deg
    feet = [adult.body_index(n) for n in adult.bodies_of("foot")]
    for f in (48, 78, 60):                                               # takeoff, landing, in the air
        q = retarget_pose(src.character, src.q[f], adult, ref)
        for a, b in zip(leg_flexion(src.character, src.q[f:f + 1]), leg_flexion(adult, q[None])):
            assert b[0] == pytest.approx(a[0], abs=2.0)
        np.testing.assert_allclose(facing(adult, q[None])[0], facing(adult, ref[None])[0], atol=1e-9)
        p = forward_kinematics(adult, torch.tensor(np.stack([q, ref]))).p.numpy()
        np.testing.assert_allclose(p[0, feet].mean(axis=0), p[1, feet].mean(axis=0), atol=1e-9)
    rng = np.random.default_rng(2)
    own = adult.default_q()
    lo, hi = adult.dof_bounds()
    euler = np.isfinite(lo) & (lo > -1)
    own[euler] = np.clip(rng.normal(scale=0.3, size=euler.sum()), lo[euler], hi[euler])
    np.testing.assert_allclose(retarget_pose(adult, own, adult, own), own, atol=1e-9)
