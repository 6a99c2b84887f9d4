"""Constrained stages beyond planted feet: sliding contacts in the problem, motions that begin
or end moving, detection settings through synthesis."""
import json

import numpy as np
import pytest
import torch

import sketchmotion as sm
from sketchmotion.detect import DetectOptions
from sketchmotion.errors import SketchError
from sketchmotion.examples import example_path
from sketchmotion.kinematics import forward_kinematics
from sketchmotion.problem import CurveEnd, SlidingPoint, build_problem


def skating_sketch() -> sm.Sketch:
    """The adult gliding on the left foot along +z (the right knee bent, its foot lifted), a
    jump with a half turn about the vertical, and the glide on along the same line."""
    ch = sm.preset("adult-male")
    y0 = ch.default_q()[1]
    c = np.cos(np.pi / 4)
    keys = [(0, y0, 0.0, (1, 0, 0, 0), 1.2), (24, y0, 1.6, (1, 0, 0, 0), 1.2), (31, y0 + 0.25, 2.05, (c, 0, c, 0), None),
            (38, y0, 2.5, (0, 0, 1, 0), 1.2), (75, y0, 2.5 + 37 / 30 * 1.8, (0, 0, 1, 0), 1.2)]
    out = []
    for f, y, z, quat, knee in keys:
        v = {"pelvis:tx": 0.0, "pelvis:ty": y, "pelvis:tz": z, "pelvis:quat": quat}
        if knee is not None:
            v["r_shank:rx"] = knee
        out.append(sm.Keyframe(f, v))
    return sm.Sketch(ch, 76, 30.0, tuple(out), "skating", ("l_foot", "l_toes", "r_foot", "r_toes"))


@pytest.fixture(scope="module")
def skating():
    return skating_sketch()


def test_sliding_contacts_enter_the_problem(skating):
    pb = build_problem(skating)
    slides = [t for t in pb.equalities if isinstance(t, SlidingPoint)]
    # the gliding foot before the takeoff and after the landing, each time on a line (its toes,
    # found sliding too, follow it)
    assert {(pb.character.body_names[t.body], t.frames[0], t.frames[-1]) for t in slides} == \
        {("l_foot", 0, 24), ("l_foot", 38, 75)}
    # per glide: the sole's three points on the floor, the point kept on its line across it
    assert sorted(len(t.normals) for t in slides) == [1] * 8
    assert sum(t.normals == ((0.0, 1.0, 0.0),) for t in slides) == 6
    # the sketch is on its lines (to the detection's tolerance) and moving along them
    ev = sm.problem.evaluate(pb, torch.tensor(pb.q_sketch), torch.tensor(pb.initial_params))
    assert max(float(ev.equalities[t.name].abs().max()) for t in slides) < 0.01
    # the skater glides in and out: no end is at rest
    assert not [t for t in pb.equalities if isinstance(t, CurveEnd)]
    assert not [o for o in pb.objectives if o.name.startswith(("rest:", "static_balance"))]


def test_a_sketch_at_rest_keeps_its_rest_ends():
    pb = build_problem(sm.load_sketch(example_path("broad-jump")))
    assert {t.end for t in pb.equalities if isinstance(t, CurveEnd)} == {"first", "last"}
    assert {o.name for o in pb.objectives if o.name.startswith("rest:")} == {"rest:0", "rest:59"}


def test_the_skater_glides_on_its_line(skating):
    """Synthesized with the defaults: converged, and, read by the kinematics module, the gliding
    foot's sole on the floor and its point on its line within 1 mm while it travels along it."""
    sol = sm.synthesize(skating, progress=False)
    assert sol.report.status == "converged", sol.report.message
    pb, q = sol.problem, torch.tensor(sol.motion.q)
    fk = forward_kinematics(pb.character, q)
    R, p = fk.R.numpy(), fk.p.numpy()
    for t in (t for t in pb.equalities if isinstance(t, SlidingPoint)):
        f = list(t.frames)
        x = np.einsum("tij,j->ti", R[f, t.body], t.local) + p[f, t.body]
        off = (x - t.origin) @ np.asarray(t.normals).T
        assert np.abs(off).max() < 1e-3, t.name
        along = x - t.origin - off @ np.asarray(t.normals)
        assert np.linalg.norm(along[-1] - along[0]) > 0.3, t.name
    assert not sol.report.violated
    # the half turn happened in the air: the pelvis faces back after the landing
    w = sol.motion.q[-1, 3:7]
    assert abs(w[0]) < 0.2 and abs(w[2]) > 0.95


def test_detection_settings_reach_synthesis(skating, tmp_path):
    with pytest.raises(SketchError, match="sketch 'skating'.*unknown body 'tail'"):
        sm.synthesize(skating, detection=DetectOptions(parts=("tail",)), progress=False)
    with pytest.raises(TypeError, match="DetectOptions"):
        sm.synthesize(skating, detection={"e": 0.02}, progress=False)
    from sketchmotion.synthesis import sketch_contacts
    _, det = sketch_contacts(skating, DetectOptions(e=0.02, n=4))
    assert det.params["e"] == 0.02 and det.params["n"] == 4
    _, det = sketch_contacts(skating, DetectOptions(parts=("l_foot",)))
    assert {c.body for c in det.contacts} == {"l_foot"}
    with pytest.raises(SketchError, match="no contact with the ground"):    # the lifted foot alone
        sketch_contacts(skating, DetectOptions(parts=("r_foot", "r_toes")))


def test_the_cli_detects_a_sketch_with_its_parts(tmp_path, capsys):
    from sketchmotion.cli import main
    sk = json.loads(example_path("broad-jump").read_text())
    sk["parts"] = ["l_foot", "r_foot"]
    path = tmp_path / "feet.json"
    path.write_text(json.dumps(sk))
    assert main(["detect", str(path), "--json", str(tmp_path / "d.json")]) == 0
    bodies = {c["body"] for c in json.loads((tmp_path / "d.json").read_text())["contacts"]}
    assert bodies == {"l_foot", "r_foot"}
    assert main(["detect", str(path), "--parts", "l_toes", "--json", str(tmp_path / "e.json")]) == 0
    assert {c["body"] for c in json.loads((tmp_path / "e.json").read_text())["contacts"]} == {"l_toes"}
    rc = main(["synthesize", str(path), "-o", str(tmp_path / "out"), "--parts", "tail", "--quiet"])
    assert rc == 2 and "unknown body 'tail'" in capsys.readouterr().err


def test_a_sliding_contact_without_a_line_is_refused_before_the_solve():
    from sketchmotion.detect import Contact
    from sketchmotion.problem.build import _sliding_term
    ch = sm.preset("adult-male")
    bad = Contact("l_foot", "sliding", "line", 3, 20, (0.0, -0.07, 0.1), None, (0.1, 0.0, 0.5), (0.0, 0.0, 0.0), 0.001)
    with pytest.raises(SketchError, match=r"sliding contact of 'l_foot' over frames 3..20: a sliding line needs a finite, "
                                          r"nonzero direction"):
        _sliding_term(ch, bad)
    good = _sliding_term(ch, Contact("l_foot", "sliding", "line", 3, 20, (0.0, -0.07, 0.1), None, (0.1, -0.002, 0.5),
                                     (0.0, 0.0, 2.0), 0.001))
    assert good.origin[1] == 0.0                         # on the floor, not below it
    np.testing.assert_allclose(np.asarray(good.normals) @ [0, 0, 1], 0, atol=1e-12)    # across the line
    np.testing.assert_allclose(np.asarray(good.normals) @ np.asarray(good.normals).T, np.eye(2), atol=1e-12)
