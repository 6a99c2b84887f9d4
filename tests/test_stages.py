"""Constrained stages beyond planted feet: sliding contacts, bars, hands, raised surfaces, motions
that begin or end moving, detection settings through synthesis."""
import json

import numpy as np
import pytest
import torch

import sketchmotion as sm
from sketchmotion.detect import DetectOptions
from sketchmotion.errors import SketchError
from sketchmotion.examples import example_path
from sketchmotion.kinematics import forward_kinematics
from sketchmotion.problem import ContactPoint, CurveEnd, SlidingPoint, build_problem

from physics_checks import assert_physical_between_frames


@pytest.fixture(scope="module")
def skating():
    """The adult gliding on the left foot along +z (the right knee bent, its foot lifted), a
    jump with a half turn about the vertical, and the glide on along the same line."""
    return sm.load_sketch(example_path("skating"))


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
    # physical between the frames too, held to the sketch's 20 rad/s (without it: the COM 4.96 mm
    # off its ballistic path between frames, segments turning 67 degrees a frame at the 99th percentile)
    assert skating.segment_speed == 20.0
    assert_physical_between_frames(sol.quality()["between_frames"])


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


def _line_distance(x, point, direction):
    d = np.asarray(direction) / np.linalg.norm(direction)
    r = x - np.asarray(point)
    return np.linalg.norm(r - np.outer(r @ d, d), axis=1)


@pytest.fixture(scope="module")
def high_bar():
    return sm.load_sketch(example_path("high-bar"))


def test_the_bar_is_found_from_the_hands_at_the_hangs_keys(high_bar):
    """The sketch keys the hands on the bar at the swing's three keys only; in between its
    interpolated hands leave the bar by centimetres, yet the hang is one stage on both hands."""
    from sketchmotion.synthesis import sketch_contacts
    m, det = sketch_contacts(high_bar)
    assert [(s.kind, s.first, s.last) for s in det.stages] == [("bar", 0, 18), ("flight", 19, 33), ("ground", 34, 50)]
    bar, = det.environment.bars
    assert bar.bodies == ("l_hand", "r_hand") and abs(bar.direction[0]) > 0.999 and bar.point[1] > 2.4
    grips = [c for c in det.contacts if c.surface is None and c.support]
    assert {(c.body, c.first, c.last) for c in grips} == {("l_hand", 0, 18), ("r_hand", 0, 18)}
    fk = forward_kinematics(m.character, m.tensor())
    for c in grips:
        b = m.character.body_index(c.body)
        x = np.einsum("tij,j->ti", fk.R[:19, b].numpy(), c.local_point) + fk.p[:19, b].numpy()
        off = _line_distance(x, bar.point, bar.direction)
        assert off[[0, 10, 18]].max() < 1e-3 and off.max() > 0.05         # on it at the keys, not between
    # without the keys the detector sees only the pauses at the swing's ends
    from sketchmotion.detect import detect
    plain = detect(m, parts=list(high_bar.parts), ground=0.0)
    assert plain.stages[0].kind == "flight"
    # the standing hands at the sides after the landing hold nothing up
    assert not [c for c in det.contacts if c.support and c.body.endswith("hand") and c.first >= 34]
    assert json.loads(json.dumps(det.to_dict()))["environment"]["bars"][0]["bodies"] == ["l_hand", "r_hand"]


def test_the_high_bar_swings_on_its_bar(high_bar):
    """Synthesized with the defaults: converged; read by the kinematics module, both grips on
    the bar within 1 mm over the whole hang while the hands turn about it; the flight physical
    between the frames; the transition poses the sketch's, as the prior has no bar releases."""
    sol = sm.synthesize(high_bar, progress=False)
    assert sol.report.status == "converged", sol.report.message
    bar, = sol.detection.environment.bars
    fk = forward_kinematics(sol.problem.character, torch.tensor(sol.motion.q))
    R, p = fk.R.numpy(), fk.p.numpy()
    grips = [t for t in sol.problem.equalities if isinstance(t, ContactPoint) and t.frames[-1] <= bar.last]
    assert len(grips) == 4                               # two points on the bar per hand
    for t in grips:
        f = list(t.frames)
        x = np.einsum("tij,j->ti", R[f, t.body], t.local) + p[f, t.body]
        assert np.linalg.norm(x - t.world, axis=1).max() < 1e-3
        assert _line_distance(x, bar.point, bar.direction).max() < 1e-3
    h = sol.problem.character.body_index("l_hand")
    turn = np.degrees(np.arccos(np.clip((np.trace(R[0, h].T @ R[bar.last, h]) - 1) / 2, -1, 1)))
    assert turn > 45.0                                   # the grip turns about the bar
    _assert_flights_physical(sol)
    fallback, = sol.report.prior_examples
    assert set(fallback["fallback"]) == {"takeoff", "landing"} and "bar stage" in fallback["fallback"]["takeoff"]
    assert not [t for t in sol.problem.objectives if t.name.startswith("transition:")]
    assert {"clearance:l_hand", "clearance:r_hand"} <= {t.name for t in sol.problem.inequalities}


def _assert_flights_physical(sol):
    """The between-frames figures: L constant within 1% read by central differences of
    the rigid bodies, the C2-interpolated COM within 3 mm of the ballistic path."""
    flights = sol.quality()["between_frames"]["flights"]
    assert flights
    for f in flights:
        assert f["angular_momentum_relative"] <= 0.01 and f["smooth_com_off_path"] <= 3e-3, f


def test_a_bar_held_by_one_hand_is_refused_before_the_solve(high_bar):
    data = high_bar.to_dict()
    data["keyframes"][1]["values"]["r_upper_arm:quat"] = [1.0, 0.0, 0.0, 0.0]   # the right arm down mid-swing
    from sketchmotion.motion import sketch_from_dict
    one = sketch_from_dict(data)
    with pytest.raises(SketchError, match=r"sketch 'high-bar': the bar stage over frames 0..18 is gripped by 'l_hand' "
                                          r"alone; a hanging stage needs both hands"):
        build_problem(one)


def test_the_handspring_lands_on_its_hands_and_its_terrain():
    """A dive from a 20 cm box onto the hands on the floor, over them and onto the feet: the
    box found from the standing feet, the hands' stage from their keys at the plant and the
    push; synthesized with the defaults, every contact on its surface within 1 mm (read by the
    kinematics module); the transitions the sketch's own (the prior has no handstands)."""
    sol = sm.synthesize("handspring", progress=False)
    assert sol.report.status == "converged", sol.report.message
    assert [k for k, _, _ in sol.problem.stages] == ["ground", "flight", "hands", "flight", "ground"]
    env = sol.detection.environment
    assert [p.height for p in env.planes] == pytest.approx([0.0, 0.2], abs=1e-4) and not env.bars
    fk = forward_kinematics(sol.problem.character, torch.tensor(sol.motion.q))
    R, p = fk.R.numpy(), fk.p.numpy()
    by_surface = {}
    for c in sol.detection.contacts:
        if not c.support:
            continue
        b = sol.problem.character.body_index(c.body)
        pts = [t for t in sol.problem.equalities if isinstance(t, (ContactPoint, SlidingPoint)) and t.body == b
               and c.first <= t.frames[0] <= c.last]
        assert pts, c
        for t in pts:
            f = list(t.frames)
            x = np.einsum("tij,j->ti", R[f, b], t.local) + p[f, b]
            off = x - t.world if isinstance(t, ContactPoint) else (x - t.origin) @ np.asarray(t.normals).T
            assert np.linalg.norm(off, axis=1).max() < 1e-3
        lowest = min(float((np.einsum("tij,j->ti", R[list(t.frames), b], t.local) + p[list(t.frames), b])[:, 1].min())
                     for t in pts)
        assert lowest == pytest.approx(c.surface, abs=1e-3), c        # resting on its surface, not above or in it
        by_surface.setdefault(round(c.surface, 3), set()).add(c.body)
    assert by_surface[0.2] == {"l_foot", "l_toes", "r_foot", "r_toes"}       # on the box
    assert {"l_hand", "r_hand"} <= by_surface[0.0]                           # hands on the floor, 20 cm below
    assert all(set(e["fallback"]) == {"takeoff", "landing"} for e in sol.report.prior_examples)
    assert sol.quality()["penetration"] <= 1e-3


def test_every_named_part_gets_its_own_contact_and_clearance():
    """The three-legged creature standing: its third foot planted like the others (its sole's
    triangle); a shank lying on its back rests on the capsule's line of points one radius
    behind its axis (its ends and middle); hands named as parts get clearance above the floor."""
    from sketchmotion.character.geometry import face_points, surface_samples
    ch = sm.preset("three-legged")
    sk = sm.Sketch(ch, 20, 30.0, (sm.Keyframe(0, {"pelvis:ty": float(ch.default_q()[1])}),), "stand",
                   ("l_foot", "r_foot", "m_foot", "l_hand"))
    pb = build_problem(sk)
    planted = {pb.character.body_names[t.body] for t in pb.equalities if isinstance(t, ContactPoint)}
    assert planted == {"l_foot", "r_foot", "m_foot"}
    assert sum(pb.character.body_names[t.body] == "m_foot" for t in pb.equalities if isinstance(t, ContactPoint)) == 3
    assert {"clearance:m_foot", "clearance:l_hand"} <= {t.name for t in pb.inequalities}
    shank = sm.preset("adult-male").body("l_shank")
    cap, = shank.shapes
    up = np.array([0.0, 0.0, 1.0])            # body frame: +z points away from the floor it lies on
    a, b = np.asarray(cap.p0), np.asarray(cap.p1)
    face = face_points(shank, surface_samples(shank).mean(axis=0), up)
    expected = np.array([a, (a + b) / 2, b]) - cap.radius * up
    assert sorted(map(tuple, np.round(face, 9))) == sorted(map(tuple, np.round(expected, 9)))
