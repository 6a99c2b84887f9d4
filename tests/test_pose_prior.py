"""The pose prior on its own: KNN, skeleton scaling, and a store that survives crashes."""
import json
import os
import signal
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

import pose_prior
from pose_prior import BOUNDS, Example, FeatureError, PosePrior, PoseStore, StoreError, rescale, scale

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def random_examples(rng, n, source="mocap"):
    lo, hi = BOUNDS[:, 0], BOUNDS[:, 1]
    X = lo + rng.random((n, 11)) * (hi - lo)
    Y = rng.normal(size=(n, 2, 3, 3))
    return [Example(x, y, source) for x, y in zip(X, Y)]


def test_package_imports_nothing_from_sketchmotion():
    code = ("import sys, pose_prior, pose_prior.store, pose_prior.prior, pose_prior.scaling;"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('sketchmotion', 'widgets')];"
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr


def test_knn_matches_brute_force_and_interpolates(rng, tmp_path):
    exs = random_examples(rng, 500)
    with PoseStore(tmp_path / "s.sqlite") as st:
        st.add_many(exs)
        pr = PosePrior(st)
        X = np.array([e.features for e in exs])
        Y = np.array([e.mass_points for e in exs])
        for _ in range(20):
            q = X[rng.integers(500)] + rng.normal(scale=0.05, size=11)
            s = pr.suggest(q, k=3)
            d = np.linalg.norm(scale(X) - scale(q), axis=1)
            best = np.argsort(d)[:3]
            assert list(s.neighbours) == [int(b) + 1 for b in best]      # store ids start at 1
            w = 1 / (d[best] + 1e-9) ** 2
            np.testing.assert_allclose(s.mass_points, np.einsum("k,kpij->pij", w / w.sum(), Y[best]), atol=1e-12)
        exact = pr.suggest(X[42])
        assert exact.neighbours[0] == 43 and exact.weights[0] > 0.999999
        np.testing.assert_allclose(exact.mass_points, Y[42], atol=1e-6)


def test_leave_one_out_against_brute_force_and_its_baselines(rng):
    X = BOUNDS[:, 0] + rng.random((40, 11)) * (BOUNDS[:, 1] - BOUNDS[:, 0])
    Y = rng.normal(size=(40, 2, 3, 3))
    D = rng.normal(size=(40, 3, 3))
    D[::2] = np.nan                                       # half the skeletons without a known default
    groups = np.repeat(np.arange(10), 4)
    pr = PosePrior()
    pr.add_arrays(X, Y, D)
    r = pr.leave_one_out(3)
    rc = pr.leave_one_out(3, groups)
    Xs = scale(X)
    for i in (0, 7, 39):
        for res, keep in ((r, np.arange(40) != i), (rc, groups != groups[i])):
            d = np.linalg.norm(Xs - Xs[i], axis=1)
            d[~keep] = np.inf
            best = np.argsort(d)[:3]
            w = 1 / (d[best] + 1e-9) ** 2
            pred = np.einsum("k,kpij->pij", w / w.sum(), Y[best])
            assert res["knn"][i] == pytest.approx(np.linalg.norm(pred - Y[i], axis=-1).mean(), rel=1e-12)
            mean = Y[keep].mean(axis=0)
            assert res["database_mean"][i] == pytest.approx(np.linalg.norm(mean - Y[i], axis=-1).mean(), rel=1e-12)
    assert np.isnan(r["sketch_pose"][::2]).all()
    assert r["sketch_pose"][1] == pytest.approx(np.linalg.norm(D[1][None] - Y[1], axis=-1).mean())
    # a held-out example is never its own neighbour: a duplicate of it elsewhere predicts it exactly
    pr2 = PosePrior()
    pr2.add_arrays(np.vstack([X, X[:1]]), np.concatenate([Y, Y[:1]]))
    assert pr2.leave_one_out(1)["knn"][0] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="labels"):
        pr.leave_one_out(3, groups[:5])
    with pytest.raises(ValueError, match="whole database"):
        pr.leave_one_out(3, np.zeros(40))


def test_incremental_index_equals_rebuilt(rng, tmp_path):
    st = PoseStore(tmp_path / "s.sqlite")
    pr = PosePrior(st)
    exs = random_examples(rng, 300)
    for e in exs[:200]:
        st.add(e)
    pr.refresh()
    for e in exs[200:]:
        pr.add(e)                     # buffered, tree rebuilt now and then
    fresh = PosePrior(st)
    for _ in range(20):
        q = exs[rng.integers(300)].features + rng.normal(scale=0.1, size=11)
        a, b = pr.suggest(q), fresh.suggest(q)
        assert a.neighbours == b.neighbours
        np.testing.assert_allclose(a.mass_points, b.mass_points)
    st.close()


def test_pose_payload_and_errors(rng, tmp_path):
    st = PoseStore(tmp_path / "s.sqlite")
    e = random_examples(rng, 1)[0]
    i = st.add(Example(e.features, e.mass_points, "user", "my jump", "adult-male", np.arange(51.0), np.ones(51)))
    s = PosePrior(st).suggest(e.features)
    assert s.skeleton == "adult-male" and s.takeoff_pose.tolist() == list(range(51))
    assert st.get(i).label == "my jump"
    with pytest.raises(StoreError, match="source"):
        Example(e.features, e.mass_points, "guess")
    with pytest.raises(FeatureError, match="11 entries"):
        Example(np.zeros(10), e.mass_points)
    with pytest.raises(FeatureError, match="missing"):
        pose_prior.feature_vector({"flight_distance": 1.0})
    with pytest.raises(StoreError, match="skeleton"):
        Example(e.features, e.mass_points, takeoff_pose=np.zeros(51))
    with pytest.raises(LookupError, match="empty"):
        PosePrior(None).suggest(e.features)
    st.close()


def test_export_import_round_trip(rng, tmp_path):
    with PoseStore(tmp_path / "a.sqlite") as a:
        a.add_many(random_examples(rng, 20) + random_examples(rng, 5, "user"))
        assert a.export_json(tmp_path / "x.json") == 25
        with PoseStore(tmp_path / "b.sqlite") as b:
            assert b.import_json(tmp_path / "x.json") == 25
            assert b.counts() == {"mocap": 20, "user": 5}
            for ea, eb in zip(a.examples(), b.examples()):
                np.testing.assert_array_equal(ea.features, eb.features)
                np.testing.assert_array_equal(ea.mass_points, eb.mass_points)
            (tmp_path / "bad.json").write_text(json.dumps({"format": "other"}))
            with pytest.raises(StoreError, match="not a pose-prior export"):
                b.import_json(tmp_path / "bad.json")
            assert len(b) == 25


WRITER = """
import sys, numpy as np
sys.path.insert(0, {root!r})
from pose_prior import PoseStore, Example, BOUNDS
st = PoseStore(sys.argv[1])
rng = np.random.default_rng(int(sys.argv[2]))
lo, hi = BOUNDS[:, 0], BOUNDS[:, 1]
for k in range(int(sys.argv[3])):
    i = st.add(Example(lo + rng.random(11) * (hi - lo), rng.normal(size=(2, 3, 3)), "user", f"w{{sys.argv[2]}}-{{k}}"))
    print(i, flush=True)
"""


def _writer(tmp_path, path, seed, n):
    script = tmp_path / "writer.py"
    script.write_text(WRITER.format(root=ROOT))
    return subprocess.Popen([sys.executable, str(script), str(path), str(seed), str(n)], stdout=subprocess.PIPE,
                            text=True)


def test_sigkill_mid_burst_loses_no_returned_add(tmp_path):
    path = tmp_path / "s.sqlite"
    PoseStore(path).close()
    p = _writer(tmp_path, path, 1, 100000)
    returned = []
    for line in p.stdout:
        returned.append(int(line))
        if len(returned) >= 150:
            break
    p.send_signal(signal.SIGKILL)
    p.wait()
    with PoseStore(path) as st:
        ids = set(st.arrays_since(0)[0].tolist())
        assert set(returned) <= ids                   # every add that returned is there
        assert st._con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_two_writers_at_once_lose_nothing(tmp_path):
    path = tmp_path / "s.sqlite"
    PoseStore(path).close()
    ps = [_writer(tmp_path, path, s, 150) for s in (11, 12)]
    outs = [p.communicate(timeout=120)[0] for p in ps]
    assert all(p.returncode == 0 for p in ps)
    ids = [int(x) for o in outs for x in o.split()]
    with PoseStore(path) as st:
        assert len(st) == 300 and sorted(ids) == sorted(st.arrays_since(0)[0].tolist())
        labels = {e.label for e in st.examples()}
        assert len(labels) == 300


def test_corrupted_and_foreign_files_are_refused_and_left_alone(tmp_path):
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"this is not a database" * 100)
    before = junk.read_bytes()
    with pytest.raises(StoreError, match="not a pose store"):
        PoseStore(junk)
    assert junk.read_bytes() == before
    foreign = tmp_path / "other.sqlite"
    con = sqlite3.connect(foreign)
    con.execute("CREATE TABLE invoices (id INTEGER)")
    con.commit()
    con.close()
    before = foreign.read_bytes()
    with pytest.raises(StoreError, match="not a sketchmotion pose store"):
        PoseStore(foreign)
    assert foreign.read_bytes() == before
    with pytest.raises(StoreError, match="a folder, not a pose store file"):     # (was sqlite's OperationalError)
        PoseStore(tmp_path)
    with PoseStore(tmp_path / "s.sqlite") as st, pytest.raises(StoreError, match="does not exist"):
        st.export_json(tmp_path / "no" / "where.json")


def _v0_store(path, rows):
    con = sqlite3.connect(path)
    con.execute(f"PRAGMA application_id = {pose_prior.store.APPLICATION_ID}")
    con.execute("PRAGMA user_version = 0")
    con.execute("CREATE TABLE examples (id INTEGER PRIMARY KEY AUTOINCREMENT, created REAL NOT NULL, "
                "source TEXT NOT NULL, features BLOB NOT NULL, mass_points BLOB NOT NULL)")
    con.executemany("INSERT INTO examples (created, source, features, mass_points) VALUES (?, ?, ?, ?)", rows)
    con.commit()
    con.close()


def test_migration_from_schema_0_and_failed_migration_keeps_the_file(rng, tmp_path):
    good = tmp_path / "v0.sqlite"
    e = random_examples(rng, 3)
    _v0_store(good, [(1.0, "mocap", x.features.tobytes(), x.mass_points.tobytes()) for x in e])
    with PoseStore(good) as st:
        assert len(st) == 3 and st.get(1).label == "" and st._con.execute("PRAGMA user_version").fetchone()[0] == 1
        np.testing.assert_array_equal(st.get(2).features, e[1].features)
    bad = tmp_path / "v0bad.sqlite"
    _v0_store(bad, [(1.0, "mocap", e[0].features.tobytes(), b"\x00" * 5)])
    before = bad.read_bytes()
    with pytest.raises(StoreError, match="migration from schema 0 failed"):
        PoseStore(bad)
    assert bad.read_bytes() == before
    assert not list(tmp_path.glob("*.migrating*"))


def test_default_location_is_the_user_data_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    p = pose_prior.default_path()
    assert str(p).startswith(str(tmp_path / "xdg")) and p.name == "pose_prior.sqlite"


def test_equation_7_scaling():
    default_a = np.array([[0, 0.6, 0], [0, 1.2, 0], [0, 1.1, 0.1]])
    pts = default_a + np.array([[0, -0.2, 0.1], [0, -0.3, 0.2], [0.1, 0.0, 0.3]])
    np.testing.assert_allclose(rescale(pts, default_a, default_a), pts)           # identity
    default_b = 0.7 * default_a                                                   # a smaller skeleton
    out = rescale(pts, default_a, default_b)
    np.testing.assert_allclose(out - default_b, 0.7 * (pts - default_a))
    both = rescale(np.stack([pts, pts]), default_a, default_b)                   # takeoff and landing
    np.testing.assert_allclose(both[1], out)


def _set_version(path, version):
    con = sqlite3.connect(path)
    con.execute(f"PRAGMA user_version = {version}")
    con.commit()
    con.close()


def _refused_untouched(path, match):
    before = path.read_bytes()
    with pytest.raises(StoreError, match=match):
        PoseStore(path)
    assert path.read_bytes() == before
    assert not list(path.parent.glob("*.migrating*"))


def test_a_store_whose_version_and_table_disagree_is_refused_untouched(rng, tmp_path):
    # a schema-1 file whose user_version reads 0: migrating it would add columns it has
    path = tmp_path / "inconsistent.sqlite"
    with PoseStore(path) as st:
        st.add_many(random_examples(rng, 2))
    _set_version(path, 0)
    _refused_untouched(path, r"inconsistent pose store: it says schema 0 .*those of schema 1")
    # a version-1 pragma over a schema-0 table likewise
    old = tmp_path / "v0_as_v1.sqlite"
    _v0_store(old, [(1.0, "mocap", e.features.tobytes(), e.mass_points.tobytes()) for e in random_examples(rng, 1)])
    _set_version(old, 1)
    _refused_untouched(old, "says schema 1 .*those of schema 0")
