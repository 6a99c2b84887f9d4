"""Transition features and mass points, DeepMimic clips, and the seed database."""
import json

import numpy as np
import pytest
import torch

from conftest import MOCAP, needs_mocap
from sketchmotion import Motion, preset
from sketchmotion.cli import main
from sketchmotion.detect import detect
from sketchmotion.kinematics import body_coms, forward_kinematics
from sketchmotion.transitions import GROUPS, leg_flexion, transitions

G = 9.81
FPS = 30.0


def ballistic_jump(vy=G * 0.25, vz=1.5):
    """Standing, a rigid ballistic flight of 15 frames (0.5 s), standing again."""
    ch = preset("adult-male")
    T = 45
    q = np.tile(ch.default_q(), (T, 1))
    for k in range(15, T):
        t = min(k - 14, 15) / FPS
        q[k, 1] += max(vy * t - 0.5 * G * t * t, 0.0)
        q[k, 2] += vz * t
    return Motion(ch, q, FPS)


def test_features_of_a_ballistic_jump():
    m = ballistic_jump()
    det = detect(m, ground=0.0)
    assert [s.kind for s in det.stages] == ["ground", "flight", "ground"]
    (tr,) = transitions(m, det)
    D, H, Dp, theta, phi, omega = tr.features[:6]
    assert D == pytest.approx(0.75, abs=0.06)                 # 1.5 m/s for 0.5 s
    assert H == pytest.approx((G * 0.25) ** 2 / (2 * G), abs=0.03)
    assert Dp == 0.0 and abs(omega) < 1e-9
    assert np.degrees(theta) == pytest.approx(np.degrees(np.arctan2(G * 0.25, 1.5)), abs=6)
    assert np.degrees(phi) == pytest.approx(np.degrees(np.arctan2(G * 0.25, 1.5)), abs=6)


def test_mass_points_relative_to_the_support():
    m = ballistic_jump()
    det = detect(m, ground=0.0)
    (tr,) = transitions(m, det)
    ch = m.character
    with torch.no_grad():
        cb = body_coms(ch, forward_kinematics(ch, m.tensor())).numpy()
    for k, t in enumerate((tr.takeoff, tr.landing)):
        for g, segs in enumerate(GROUPS.values()):
            idx = [i for i, b in enumerate(ch.bodies) if b.segment in segs]
            w = ch.masses[idx]
            com = (w[:, None] * cb[t, idx]).sum(0) / w.sum()
            rel = com - tr.support[k]
            # canonical frame: x along the flight (+Z world here), y up, z = x cross y (= +X world)
            np.testing.assert_allclose(tr.mass_points[k, g], [rel[2], rel[1], rel[0]], atol=1e-9)
        assert abs(tr.support[k][1]) < 0.01                   # the support centre is on the floor
    # lower body (pelvis and legs) about 0.4 of stature up, upper body (trunk and head) about 0.78
    assert 0.6 < tr.mass_points[0, 0, 1] < 0.8 and 1.25 < tr.mass_points[0, 1, 1] < 1.45


def _deepmimic():
    return pytest.importorskip("pybullet_data", reason="pybullet (DeepMimic clips) is not installed")


def test_leg_flexion_reads_the_joint_angles_it_is_given():
    """Rig-independent knee and trunk-thigh angles from joint positions: a knee bent 60 deg reads
    60 and leaves the hip at 0; both thighs raised 40 deg read a hip flexion of 40, as does the
    trunk pitched 40 deg forward over straight legs (the root turned, the legs turned back)."""
    from sketchmotion.rotations_numpy import quat_multiply
    ch = preset("adult-male")
    T = 3
    q = np.tile(ch.default_q(), (T, 1))
    for s in ("l", "r"):
        q[0, ch.dof_index(f"{s}_shank:rx")] = np.radians(60)
        i = ch.q_start[ch.body_index(f"{s}_thigh")]
        q[1, i:i + 4] = [np.cos(np.radians(-20)), np.sin(np.radians(-20)), 0, 0]     # thigh forward (-x)
    pitch = np.array([np.cos(np.radians(20)), np.sin(np.radians(20)), 0, 0])          # trunk forward (+x)
    q[2, 3:7] = quat_multiply(q[2, 3:7], pitch)
    for s in ("l", "r"):
        i = ch.q_start[ch.body_index(f"{s}_thigh")]
        q[2, i:i + 4] = [pitch[0], -pitch[1], 0, 0]
    knee, hip = leg_flexion(ch, q)
    np.testing.assert_allclose(knee, [60, 0, 0], atol=1e-6)
    np.testing.assert_allclose(hip, [0, 40, 40], atol=1e-6)


def test_deepmimic_clip_and_character():
    _deepmimic()
    from sketchmotion.io.deepmimic import clip_paths, deepmimic_character, load_deepmimic
    ch = deepmimic_character()
    assert ch.n_dofs == 43 and ch.total_mass == pytest.approx(45.0)
    paths = clip_paths()
    assert {"jump", "run", "spin", "spinkick", "kick", "cartwheel", "backflip", "roll"} <= set(paths)
    m = load_deepmimic(paths["jump"])
    raw = json.loads(paths["jump"].read_text())["Frames"]
    assert m.fps == 60.0 and m.duration == pytest.approx(sum(f[0] for f in raw), abs=1 / 60)
    np.testing.assert_allclose(m.q[0], raw[0][1:44] / np.r_[1, 1, 1, [np.linalg.norm(raw[0][4:8])] * 4,
                                                              np.ones(36)], atol=1e-9)
    with torch.no_grad():
        fk = forward_kinematics(ch, m.tensor()[:1])
    ankle = fk.p[0, ch.body_index("right_ankle"), 1].item()
    assert ankle == pytest.approx(0.05, abs=0.02)            # the sole sits 5 cm below the ankle


def test_seed_database_and_cli(tmp_path, capsys):
    _deepmimic()
    from sketchmotion.prior import default_prior
    store = tmp_path / "seed.sqlite"
    assert main(["prior", "build", "--store", str(store), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["prior", "info", "--store", str(store), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["examples"] >= 10 and info["by_source"] == {"mocap": info["examples"]}
    assert info["by_skeleton"] == {"deepmimic-humanoid3d": info["examples"]}
    pr = default_prior(store)                                # already seeded: not rebuilt
    assert len(pr) == info["examples"]
    ex = pr.store.examples()[0]
    assert ex.takeoff_pose.shape == (43,) and ex.meta["clip"].startswith("humanoid3d_")
    s = pr.suggest(ex.features)
    assert s.neighbours[0] == ex.id and s.skeleton == "deepmimic-humanoid3d"
    assert main(["prior", "info", "--store", str(tmp_path / "none.sqlite")]) == 2


@needs_mocap
def test_leave_one_out_knn_beats_both_baselines(tmp_path):
    """On the seed from DeepMimic and the shared mocap, the KNN suggestion's mass points are closer
    to the held-out transition's than the database mean and the sketch's standing pose (where
    the skeleton's standing pose is known)."""
    _deepmimic()
    from pose_prior import PosePrior, PoseStore
    from sketchmotion.prior import DEEPMIMIC, build_seed
    with PoseStore(tmp_path / "seed.sqlite") as st:
        build_seed([DEEPMIMIC, str(MOCAP)], st, progress=False)
        r = PosePrior(st).leave_one_out(3)
        has = ~np.isnan(r["sketch_pose"])
        assert len(r["knn"]) >= 100 and has.sum() >= 10
        assert r["knn"].mean() < 0.9 * r["database_mean"].mean()
        assert r["knn"][has].mean() < r["sketch_pose"][has].mean()
        assert r["knn"][has].mean() < r["database_mean"][has].mean()


def test_default_prior_reseeds_a_stale_seed_and_keeps_user_examples(tmp_path):
    """A store seeded by another SEED_VERSION gets its DeepMimic examples rebuilt (one
    transaction); the user's accepted examples stay."""
    _deepmimic()
    import sqlite3
    from pose_prior import Example, PoseStore
    from sketchmotion.prior import SEED_VERSION, default_prior
    path = tmp_path / "seed.sqlite"
    n = len(default_prior(path))
    with PoseStore(path) as st:
        user = st.add(Example(np.zeros(11), np.zeros((2, 3, 3)), "user", "mine"))
    con = sqlite3.connect(path)
    con.execute("UPDATE examples SET meta = json_set(meta, '$.seed_version', 1) WHERE source = 'mocap'")
    con.commit()
    con.close()
    pr = default_prior(path)
    exs = pr.store.examples()
    assert len(pr) == n + 1 and sum(e.source == "mocap" for e in exs) == n
    assert all(e.meta["seed_version"] == SEED_VERSION for e in exs if e.source == "mocap")
    assert [e.label for e in exs if e.source == "user"] == ["mine"] and pr.store.get(user).label == "mine"
    assert len(default_prior(path)) == n + 1                     # current: left as it is


def test_default_prior_without_a_writable_data_dir_uses_a_temporary_store(tmp_path, monkeypatch):
    """A user data dir that cannot hold the store (a read-only home): the default prior is a
    temporary seeded store for the process, with a warning, reused by later calls (it was a bare
    FileNotFoundError out of synthesize); a damaged file where a store is asked for stays an error."""
    _deepmimic()
    import sketchmotion.prior as prior_mod
    from pose_prior import StoreError, StoreUnavailable
    (tmp_path / "home").write_text("a file where a folder should be")
    monkeypatch.setattr(prior_mod, "default_path", lambda: tmp_path / "home" / "sketchmotion" / "p.sqlite")
    monkeypatch.setattr(prior_mod, "_FALLBACK", None)
    with pytest.warns(UserWarning, match="using a temporary pose store"):
        pr = prior_mod.default_prior()
    assert len(pr) > 20 and pr.store.path != tmp_path / "home" / "sketchmotion" / "p.sqlite"
    again = prior_mod.default_prior()
    assert again.store.path == pr.store.path and len(again) == len(pr)
    with pytest.raises(StoreUnavailable):                      # an explicit path is not replaced
        prior_mod.default_prior(tmp_path / "home" / "p.sqlite")
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not a database" * 50)
    with pytest.raises(StoreError, match="not a pose store"):
        prior_mod.default_prior(junk)
