"""The widgets' logic, driven through their controls (slider values set, buttons clicked) as a
notebook user would, without a browser: the sketch they build, the poses they edit, the store
they write, the motions they synthesize and show."""
import numpy as np
import pytest

pytest.importorskip("ipywidgets")

from sketchmotion import SketchError, load_sketch  # noqa: E402
from sketchmotion.synthesis import resolve_sketch  # noqa: E402
from sketchmotion.transitions import group_coms  # noqa: E402
from widgets import KeyframeSketcher, MotionViewer, TransitionPoseWidget  # noqa: E402
from widgets.app import EMPTY, SketcherApp  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def prior(tmp_path_factory):
    """The seed prior in a store of its own (accepted poses must not reach the user's)."""
    from sketchmotion.prior import default_prior
    return default_prior(tmp_path_factory.mktemp("prior") / "seed.sqlite")


def keys_of(sketch):
    return {k.frame: dict(k.values) for k in sketch.keyframes}


def test_sketcher_sets_and_removes_keys_through_its_controls():
    s = KeyframeSketcher("broad-jump")
    example = keys_of(resolve_sketch("broad-jump"))
    assert keys_of(s.sketch) == example
    s.frame.value, s.dof.value = 40, "pelvis:ty"
    before = bytes(s.image.value)
    assert s.value.value == pytest.approx(s.motion.q[40, s.character.dof_index("pelvis:ty")])
    s.value.value = 1.3
    s.key_button.click()
    assert s.error is None and keys_of(s.sketch)[40] == {"pelvis:ty": 1.3}
    assert s.motion.q[40, s.character.dof_index("pelvis:ty")] == pytest.approx(1.3)   # the curve passes it
    assert bytes(s.image.value).startswith(PNG) and bytes(s.image.value) != bytes(before)                   # redrawn
    assert "<b>40</b>: pelvis:ty = 1.300 m" in s.key_list.value          # the key list shows values
    assert "<b>33</b>: pelvis:tx = 0.000 m, pelvis:ty = 1.244 m, pelvis:tz = 0.600 m" in s.key_list.value
    s.remove_button.click()
    assert keys_of(s.sketch) == example
    s.remove_button.click()                            # nothing keyed there any more: said, not raised
    assert "no pelvis:ty key at frame 40" in s.error and keys_of(s.sketch) == example


def test_value_sliders_span_what_each_dof_kind_needs_with_a_numeric_box():
    """The root's height from the floor to twice its standing height, a horizontal translation
    2.5 m either side, an Euler angle its joint's limits: under 1 cm (or 0.5 deg) per pixel of
    the 560 px slider; the box beside it follows the slider and sets it."""
    s = KeyframeSketcher("broad-jump")
    ch = s.character
    zero = ch.default_q()
    lo, hi = ch.dof_bounds()
    for dof, (a, b) in {"pelvis:ty": (0.0, 2 * zero[ch.dof_index("pelvis:ty")]), "pelvis:tz": (-2.5, 2.5),
                        "l_shank:rx": tuple(np.degrees([lo[ch.dof_index("l_shank:rx")], hi[ch.dof_index("l_shank:rx")]]))
                        }.items():
        s.dof.value = dof
        assert (s.value.min, s.value.max) == pytest.approx((a, b)) and (s.value_box.min, s.value_box.max) == (s.value.min, s.value.max)
        per_px = (b - a) / 560
        assert per_px <= (0.01 if dof.startswith("pelvis:t") else 0.5), (dof, per_px)
    s.dof.value = "pelvis:ty"
    s.value_box.value = 1.234                                   # typed in the box
    assert s.value.value == pytest.approx(1.234)
    s.key_button.click()
    assert s.error is None and keys_of(s.sketch)[s.frame.value]["pelvis:ty"] == pytest.approx(1.234)


def test_sketcher_refuses_bad_keys_and_keeps_its_keys():
    s = KeyframeSketcher("broad-jump")
    keys = keys_of(s.sketch)
    for frame, dof, value, msg in [(60, "pelvis:ty", 1.0, "outside the motion"), (10, "pelvis:qw", 1.0, "not a DOF"),
                                   (10, "knee", 1.0, "not a DOF"), (10, "pelvis:ty", float("nan"), "finite"),
                                   (2.5, "pelvis:ty", 1.0, "whole number")]:
        with pytest.raises(SketchError, match=msg):
            s.set_key(frame, dof, value)
        assert keys_of(s.sketch) == keys
    with pytest.raises(SketchError, match="no key at frame 3"):
        s.remove_key(3)


def test_sketcher_starts_empty_and_saves_a_sketch_that_loads_back(tmp_path):
    s = KeyframeSketcher(character="child", n_frames=30, fps=24.0, name="hop")
    assert s.keys == {} and "none yet" in s.key_list.value
    s.frame.value, s.dof.value = 12, "l_shank:rx"             # an Euler angle: the slider in degrees
    assert s.value.description == "value (deg)"
    s.value.value = 45.0
    s.key_button.click()
    assert s.keys == {12: {"l_shank:rx": pytest.approx(np.radians(45.0))}}       # keyed in radians
    s.remove_key(12)
    s.set_key(5, "pelvis:ty", 0.7)
    s.set_key(5, "l_shank:rx", 0.4)
    s.set_key(20, "pelvis:tz", 0.5)
    s.save(tmp_path / "hop.json")
    back = load_sketch(tmp_path / "hop.json")
    assert back.character.name == "child" and back.n_frames == 30 and back.fps == 24.0
    assert keys_of(back) == {5: {"pelvis:ty": 0.7, "l_shank:rx": 0.4}, 20: {"pelvis:tz": 0.5}}
    s.remove_key(5)
    assert keys_of(s.sketch) == {20: {"pelvis:tz": 0.5}}


def test_sketcher_synthesizes_with_progress_and_shows_the_result(prior):
    s = KeyframeSketcher("broad-jump", prior=prior)
    s.synthesize(callback=lambda info: None)                    # a first result on screen
    seen = []
    # while the next solve runs: the old result hidden, the bar moving with the continuation and
    # the violation (never back), not with the step count against the cap
    s.synthesize(callback=lambda info: seen.append((s.progress.value, s.result.children[0].value
                                                    if hasattr(s.result.children[0], "value") else None)))
    bars = [b for b, _ in seen]
    assert all("solving" in str(note) for _, note in seen)
    assert bars == sorted(bars) and bars[-1] >= 0.75 and bars[0] < 0.3
    assert bars[-1] > len(bars) / 60 + 0.3       # ahead of iterations / cap: the solve converges well before it
    s.synth_button.click()
    sol = s.solution
    assert s.error is None and sol.report.status == "converged" and s.progress.value == 1.0
    assert sol.quality()["flight_com_acceleration_error"] <= 1e-3
    v = s.viewer
    tabs, misses = s.result.children
    assert tabs.titles == ("3D", "frames") and tabs.children[1] is v.widget and v.labels[0] == "sketch"
    v3 = tabs.children[0]                                       # the 3D viewer: the sketch faded under the result
    assert [m["label"] for m in v3.motions] == ["sketch", "synthesized (converged)"]
    assert [m["opacity"] for m in v3.motions] == [0.35, 1.0] and v3.stages == [list(st) for st in sol.problem.stages]
    assert "keys not met" in misses.value and "frame 25 pelvis:tz" in misses.value       # soft keys, said so
    first = bytes(v.image.value)
    v.frame.value = 30
    assert bytes(v.image.value).startswith(PNG) and bytes(v.image.value) != bytes(first)
    assert v.time.value == "t = 1.00 s, flight"                 # frame 30 of 26-40 in the air
    active = lambda f: [c for c in v.contacts if c.first <= f <= c.last]       # noqa: E731  the squares drawn
    assert v.contacts == sol.detection.contacts and not active(30) and {c.body for c in active(10)} >= {"l_foot", "r_foot"}
    s.poses_button.click()                                      # the transition-pose editor below
    ed = s.poses_editor
    assert s.error is None and s.editor_box.children == (ed.widget,) and s.result.children == (tabs, misses)   # both kept
    assert [e.frames for e in ed.editors] == [(25, 41)] and ed.prior is prior


def test_sketcher_retimes_a_stage_and_refines_its_result(prior):
    """Section 9's edits through the controls: the flight retimed from 0.5 to 0.6 s (the sketch
    three frames longer, its landing keys moved); then, after a synthesis, a kick keyed at the
    peak and solved as a later pass (its first pass's contacts kept, the key met)."""
    s = KeyframeSketcher("karate-kick", prior=prior)
    labels = [label for label, _ in s.stage.options]
    assert labels == ["0 ground (0.87 s)", "1 flight (0.50 s)", "2 ground (0.63 s)"]
    s.stage.value, s.duration.value = 1, 0.6
    s.retime_button.click()
    assert s.error is None and s.n_frames == 63 and s.frame.max == 62 and sorted(s.keys) == [25, 34, 44]
    assert [label for label, _ in s.stage.options][1] == "1 flight (0.60 s)"
    s = KeyframeSketcher("karate-kick", prior=prior)
    s.refine_button.click()                                     # nothing solved yet: refused, said so
    assert "synthesize first" in str(s.error)
    s.synth_button.click()
    first = s.solution
    assert s.error is None and first.report.status == "converged"
    s.set_key(33, "r_shank:rx", 0.9)
    s.refine_button.click()
    sol = s.solution
    assert s.error is None and sol is not first and sol.report.status == "converged"
    assert sol.motion.q[33, sol.problem.character.dof_index("r_shank:rx")] == pytest.approx(0.9, abs=1e-6)
    assert sol.problem.stages == first.problem.stages and s.result.children[0].children[1] is s.viewer.widget


def test_transition_widget_moves_a_mass_point_accepts_and_synthesizes(prior):
    w = TransitionPoseWidget("broad-jump", prior=prior)
    assert len(w.editors) == 1 and all(r.mass_point_error <= 0.01 for r in w.results.values())
    ed = w.editor
    assert ed.suggestion is not None and "examples" in w.info.value
    before = ed.mass_points("takeoff").copy()
    w.point.value = "lower_body"
    w.delta[1].value = -5.0                                  # 5 cm lower, in the transition frame
    w.move_button.click()
    assert w.error is None and [d.value for d in w.delta] == [0.0, 0.0, 0.0]
    assert "moved lower_body by [0, -5, 0] cm" in w.status.value          # no float noise
    after = ed.mass_points("takeoff")
    assert np.linalg.norm(after - ed.targets[0], axis=1).max() <= 0.01          # IK meets the targets
    assert ed.targets[0][0] - before[0] == pytest.approx([0.0, -0.05, 0.0])
    assert np.allclose(ed.targets[0][1:], before[1:])                           # the other two stay
    # the dots drawn are the pose's mass points in world coordinates
    assert np.abs(ed.world_points("takeoff") - group_coms(w.motion.character, ed.poses[0][None])[0]).max() < 1e-12
    n = len(prior)
    w.accept_button.click()
    assert w.error is None and len(prior) == n + 1 and "stored as example" in w.status.value
    assert str(prior.store.path) in w.status.value                  # it says which store it wrote to
    stored = prior.store.get(max(e.id for e in prior.store.examples()))
    assert stored.source == "user" and np.allclose(stored.takeoff_pose, ed.poses[0])
    w.undo_button.click()                                          # undone: gone from the store and the index
    assert w.error is None and len(prior) == n and len(prior.store) == n and "removed example" in w.status.value
    assert stored.id not in {e.id for e in prior.store.examples()}
    w.undo_button.click()
    assert "nothing accepted here to undo" in str(w.error) and len(prior) == n
    w.accept_button.click()
    assert len(prior) == n + 1
    w.similarity.value = 1e-3
    assert w.error is None and ed.similarity == pytest.approx(1e-3)
    w.synth_button.click()
    sol = w.solution
    assert w.error is None and sol.report.status == "converged" and w.progress.value == 1.0
    assert w.result.children[0].titles == ("3D", "frames") and "keys not met" in w.result.children[1].value
    assert set(sol.transition_poses) == set(ed.frames)
    assert np.allclose(sol.transition_poses[ed.frames[0]], ed.poses[0])


def test_transition_widget_states_iks_reach_as_it_is(prior):
    """A target IK meets is reported to the millimetre; one out of reach (the arms 60 cm up,
    the feet planted) is called out of reach, with the closest IK can come when nothing pulls
    the pose toward the sketch's, which is no farther than the posed result."""
    w = TransitionPoseWidget("broad-jump", prior=prior)
    assert "IK meets them to" in w.info.value
    for _ in range(2):
        w.move("arms", [0.0, 30.0, 0.0])
    res = w.results[(0, "takeoff")]
    free = w.editor.reach("takeoff")
    assert res.mass_point_error > 0.01 and free.mass_point_error > 0.01
    assert free.mass_point_error <= res.mass_point_error + 1e-3
    assert f"IK gets within {1000 * res.mass_point_error:.0f} mm: the targets are out of reach" in w.info.value
    assert np.allclose(w.editor.poses[0], res.q)               # reach() left the pose as it was


def test_transition_widget_reset_returns_to_the_suggestion(prior):
    w = TransitionPoseWidget("broad-jump", prior=prior)
    start = w.editor.targets[0].copy()
    w.move("arms", [10.0, 0.0, 0.0])
    assert not np.allclose(w.editor.targets[0], start)
    w.reset_button.click()
    assert np.allclose(w.editor.targets[0], start)
    assert np.linalg.norm(w.editor.mass_points("takeoff") - start, axis=1).max() <= 0.01     # re-posed
    with pytest.raises(ValueError, match="point must be one of"):
        w.move("feet", [1.0, 0.0, 0.0])


def test_viewer_shows_motions_side_by_side_and_checks_them():
    sk = resolve_sketch("broad-jump")
    m = sk.interpolate()
    v = MotionViewer(m, m, labels=("a", "b"))
    assert bytes(v.image.value).startswith(PNG) and v.frame.max == m.n_frames - 1
    v.show(m.n_frames)                                        # past the end: said, not raised
    assert "outside the motion" in v.error
    with pytest.raises(ValueError, match="different lengths"):
        MotionViewer(m, m.frames(0, 10))
    with pytest.raises(ValueError, match="2 motions but 1 labels"):
        MotionViewer(m, m, labels=("a",))
    with pytest.raises(TypeError, match="Motion objects"):
        MotionViewer(sk)


def test_widgets_refuse_bad_input_where_it_enters(tmp_path):
    from sketchmotion import CharacterError
    with pytest.raises(SketchError, match="neither a sketch file nor an example"):
        KeyframeSketcher("no-such-example")
    with pytest.raises(CharacterError):
        KeyframeSketcher(character="giraffe")
    with pytest.raises(SketchError, match="positive whole number of frames"):
        KeyframeSketcher(n_frames=0)
    with pytest.raises(ValueError, match="no such store file"):
        TransitionPoseWidget("broad-jump", prior=tmp_path / "missing.sqlite")
    standing = KeyframeSketcher(n_frames=20).sketch               # on the ground throughout: no flight
    with pytest.raises(ValueError, match="no takeoff and landing"):
        TransitionPoseWidget(standing, prior=None)


def test_sketcher_keys_ball_joints_as_rotation_vectors():
    """The twist jumps key the pelvis' quaternion: the sketcher shows it as a rotation vector
    (90 deg about y after the first turn) and keys a new one from its three sliders."""
    s = KeyframeSketcher("twist-jumps")
    assert "pelvis:quat" in s.dof.options and "l_thigh:quat" in s.dof.options
    s.frame.value, s.dof.value = 26, "pelvis:quat"
    assert s.value.layout.display == "none" and s.rotation_box.layout.display is None
    assert [sl.value for sl in s.rotation] == pytest.approx([0.0, 90.0, 0.0], abs=1e-6)
    s.frame.value = 35
    for sl, v in zip(s.rotation, (0.0, 45.0, 0.0)):
        sl.value = v
    s.key_button.click()
    assert s.error is None
    half = np.radians(22.5)
    assert keys_of(s.sketch)[35]["pelvis:quat"] == pytest.approx((np.cos(half), 0.0, np.sin(half), 0.0))
    ch = s.character
    i = ch.q_start[ch.body_index("pelvis")] + 3
    assert s.motion.q[35, i:i + 4] == pytest.approx([np.cos(half), 0.0, np.sin(half), 0.0])
    s.dof.value = "pelvis:ty"                                   # back to one slider
    assert s.value.layout.display is None and s.rotation_box.layout.display == "none"
    for bad, msg in (([0.0, 0.0, 0.0, 0.0], "zero quaternion"), (["a", "b", "c", "d"], "4 finite numbers"),
                     ([1.0, 0.0], "4 finite numbers")):
        with pytest.raises(SketchError, match=msg):
            s.set_key(10, "pelvis:quat", bad)
    assert 10 not in s.keys


def test_an_own_prior_starts_from_the_seed_and_keeps_its_accepts_to_itself(tmp_path, monkeypatch):
    """A notebook's or student's own store: the seed examples only (not what others accepted into
    the default store), and what is accepted into it stays there."""
    import pose_prior.store as store_mod
    from pose_prior import Example
    from sketchmotion.prior import default_prior, own_prior
    monkeypatch.setattr(store_mod, "default_path", lambda: tmp_path / "shared.sqlite")
    import sketchmotion.prior as prior_mod
    monkeypatch.setattr(prior_mod, "default_path", lambda: tmp_path / "shared.sqlite")
    shared = default_prior()
    seed = len(shared)
    e = shared.store.examples()[0]
    shared.add(Example(e.features, e.mass_points, "user", "someone else's", e.skeleton))
    mine = own_prior(tmp_path / "mine.sqlite")
    assert len(mine) == seed and {x.source for x in mine.store.examples()} == {"mocap"}
    i = mine.add(Example(e.features, e.mass_points, "user", "mine", e.skeleton))
    assert len(mine) == seed + 1 and len(default_prior()) == seed + 1       # the shared one did not change
    again = own_prior(tmp_path / "mine.sqlite")                              # reopened, not reseeded
    assert len(again) == seed + 1 and i in {x.id for x in again.store.examples()}
    assert not (tmp_path / "mine.sqlite.tmp").exists()
    again.remove(i)
    assert len(again) == seed and len(own_prior(tmp_path / "mine.sqlite")) == seed
    with pytest.raises(KeyError, match="no example"):
        again.remove(i)


def test_the_app_opens_examples_and_empty_sketches(prior):
    app = SketcherApp("high-bar", prior=prior)
    assert app.body.children == (app.sketcher.widget,) and app.sketcher.name == "high-bar"
    assert app.character.disabled                                  # the example names its character
    app.example.value = EMPTY
    assert not app.character.disabled
    app.character.value = "child"
    app.load_button.click()
    assert app.error is None and app.sketcher.character.name == "child" and app.sketcher.keys == {}
    assert app.body.children == (app.sketcher.widget,) and "empty sketch of child" in app.status.value
    with pytest.raises(ValueError, match="unknown example 'moonwalk'"):
        SketcherApp("moonwalk")
