import json

import numpy as np
import pytest

from sketchmotion import Keyframe, Motion, Sketch, SketchError, load_sketch, preset, sketch_from_dict


def broad_jump_sketch():
    ch = preset("adult-male")
    y0 = ch.default_q()[1]
    kf = [Keyframe(10, {"pelvis:tx": 0.0, "pelvis:ty": y0, "pelvis:tz": 0.0}),
          Keyframe(20, {"pelvis:tx": 0.0, "pelvis:ty": y0 + 0.35, "pelvis:tz": 0.6}),
          Keyframe(30, {"pelvis:tx": 0.0, "pelvis:ty": y0, "pelvis:tz": 1.2})]
    return Sketch(ch, 41, 30.0, tuple(kf), name="broad-jump", parts=("l_foot", "r_foot"))


def test_interpolation_hits_keys_and_holds_outside():
    sk = broad_jump_sketch()
    m = sk.interpolate()
    ch = sk.character
    ty, tz = ch.dof_index("pelvis:ty"), ch.dof_index("pelvis:tz")
    y0 = ch.default_q()[1]
    assert m.q[20, ty] == pytest.approx(y0 + 0.35) and m.q[30, tz] == pytest.approx(1.2)
    assert np.all(m.q[:11, tz] == 0.0) and np.all(m.q[30:, tz] == pytest.approx(1.2))
    # shape preserving: no overshoot above the peak key, monotone forward travel
    assert m.q[:, ty].max() == pytest.approx(y0 + 0.35)
    assert np.all(np.diff(m.q[:, tz]) >= -1e-12)
    # DOFs that no keyframe sets keep the default pose
    np.testing.assert_array_equal(m.q[:, 7:], np.tile(ch.default_q()[7:], (41, 1)))


def test_quaternion_keys_slerp():
    ch = preset("adult-male")
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)    # 90 degrees about y
    sk = Sketch(ch, 21, 30.0, (Keyframe(0, {"pelvis:quat": [1, 0, 0, 0]}),
                               Keyframe(20, {"pelvis:quat": [c, 0, s, 0]})))
    q = sk.interpolate().q[:, 3:7]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    half = np.array([np.cos(np.pi / 8), 0, np.sin(np.pi / 8), 0])
    np.testing.assert_allclose(q[10], half, atol=1e-12)
    angles = 2 * np.arccos(np.clip(q[:, 0], -1, 1))
    np.testing.assert_allclose(np.diff(angles), np.pi / 2 / 20, atol=1e-9)   # constant angular rate


def test_sketch_file_round_trip(tmp_path):
    sk = broad_jump_sketch()
    p = tmp_path / "bj.json"
    sk.save(p)
    back = load_sketch(p)
    assert back.to_dict() == sk.to_dict()
    np.testing.assert_array_equal(back.interpolate().q, sk.interpolate().q)
    for name in ("bj.toml", "bj.txt"):          # JSON under another suffix would not load back
        with pytest.raises(SketchError, match="give a .json path"):
            sk.save(tmp_path / name)
        assert not (tmp_path / name).exists()
    assert json.loads(p.read_text())["character"] == "adult-male"


def test_sketch_with_custom_character_file(tmp_path):
    from sketchmotion import save_character
    ch = preset("adult-male", height=1.9)
    save_character(ch, tmp_path / "tall.json")
    (tmp_path / "s.json").write_text(json.dumps({
        "format": "sketchmotion-sketch", "version": 1, "character": "tall.json", "fps": 30, "frames": 5,
        "keyframes": [{"frame": 0, "values": {"l_shank:rx": 0.5}}]}))
    sk = load_sketch(tmp_path / "s.json")
    assert sk.character.n_dofs == 51 and sk.interpolate().q[3, sk.character.dof_index("l_shank:rx")] == 0.5
    assert load_sketch(tmp_path / "s.json").to_dict()["character"] == "tall.json"


def test_toml_sketch(tmp_path):
    (tmp_path / "s.toml").write_text('format = "sketchmotion-sketch"\nversion = 1\nfps = 24\nframes = 10\n'
                                     'character = "child"\n[[keyframes]]\nframe = 3\nvalues = { "pelvis:ty" = 0.5 }\n')
    sk = load_sketch(tmp_path / "s.toml")
    assert sk.character.name == "child" and sk.interpolate().q[9, 1] == 0.5


@pytest.mark.parametrize("kf,msg", [
    (Keyframe(50, {"pelvis:tx": 0.0}), "outside the motion"),
    (Keyframe(-1, {"pelvis:tx": 0.0}), "outside the motion"),
    (Keyframe(3, {"pelvis:tq": 0.0}), "did you mean .*'pelvis:tx'"),
    (Keyframe(3, {"pelvis:qw": 1.0}), "pelvis:quat"),
    (Keyframe(3, {"pelvis:quat": [0, 0, 0, 0]}), "zero quaternion"),
    (Keyframe(3, {"l_shank:quat": [1, 0, 0, 0]}), "no quaternion joint"),
    (Keyframe(3, {"pelvis:tx": float("nan")}), "finite"),
    (Keyframe(3, {}), "sets no values"),
    (Keyframe(2.5, {"pelvis:tx": 0.0}), "whole number"),
])
def test_bad_keyframes(kf, msg):
    with pytest.raises(SketchError, match=msg):
        Sketch(preset("adult-male"), 10, 30.0, (kf,))


def test_bad_sketch_files(tmp_path):
    with pytest.raises(SketchError, match="two keyframes at frame 2"):
        Sketch(preset("adult-male"), 10, 30.0, (Keyframe(2, {"pelvis:tx": 0}), Keyframe(2, {"pelvis:ty": 1})))
    with pytest.raises(SketchError, match="unknown body 'tail'"):
        Sketch(preset("adult-male"), 10, 30.0, parts=("tail",))
    p = tmp_path / "x.json"
    p.write_text("{not json")
    with pytest.raises(SketchError, match="not a valid sketch"):
        load_sketch(p)
    with pytest.raises(SketchError, match="frames: missing"):
        sketch_from_dict({"fps": 30, "character": "adult-male"})
    with pytest.raises(SketchError, match="character"):
        sketch_from_dict({"fps": 30, "frames": 3, "character": "dragon"})
    with pytest.raises(SketchError, match="fps"):
        sketch_from_dict({"fps": -3, "frames": 3})
    for bad in (0, -5.0, "fast", True, float("nan")):
        with pytest.raises(SketchError, match="segment_speed: .*positive number of rad/s"):
            sketch_from_dict({"fps": 30, "frames": 3, "segment_speed": bad})


def test_a_sketchs_segment_speed_travels_with_it(tmp_path):
    """Saved, loaded, retargeted and retimed, the sketch keeps the speed synthesis holds it to."""
    from dataclasses import replace

    from sketchmotion.retarget import retarget_sketch
    sk = replace(broad_jump_sketch(), segment_speed=20.0)
    sk.save(tmp_path / "s.json")
    back = load_sketch(tmp_path / "s.json")
    assert back.segment_speed == 20.0 and json.loads((tmp_path / "s.json").read_text())["segment_speed"] == 20.0
    assert retarget_sketch(back, preset("child")).segment_speed == 20.0
    assert "segment_speed" not in broad_jump_sketch().to_dict()


def test_motion_validation():
    ch = preset("adult-male")
    with pytest.raises(ValueError, match=r"\(T, 51\)"):
        Motion(ch, np.zeros((3, 50)), 30)
    q = np.tile(ch.default_q(), (3, 1))
    q[1, 10] = np.nan
    with pytest.raises(ValueError, match="frame 1"):
        Motion(ch, q, 30)
    with pytest.raises(ValueError, match="fps"):
        Motion(ch, np.tile(ch.default_q(), (3, 1)), 0)
    m = Motion(ch, np.tile(ch.default_q(), (3, 1)), 30)
    with pytest.raises(ValueError):
        m.q[0, 0] = 1.0          # motions are read-only data
    phys = m.physics()
    assert phys["com"].shape == (3, 3) and np.abs(phys["angular_momentum"]).max() < 1e-12
