"""BVH import/export: every shared clip, round trips, an independent reader, broken files."""
import string

import bvhio
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import manifest, mocap_params, needs_mocap, random_q
from sketchmotion.character import preset
from sketchmotion.errors import BVHError, CharacterError
from sketchmotion.io.bvh import load_bvh, parse_bvh, read_bvh_file, write_bvh
from sketchmotion.kinematics import center_of_mass, forward_kinematics
from sketchmotion.motion import Motion

EXPECTED_UNITS = {"cmu_01": "cmu", "sfu": "inch", "bandai": "cm", "cmu_05": "cm"}


def _unit_for(name):
    return next(v for k, v in EXPECTED_UNITS.items() if name.startswith(k))


@pytest.mark.parametrize("path", mocap_params())
def test_every_shared_clip_loads(path):
    imp = load_bvh(path)
    meta = manifest()[path.name]
    m, ch = imp.motion, imp.character
    assert m.n_frames == meta["frames"]
    assert m.fps == pytest.approx(meta["fps"], rel=2e-4)
    assert imp.report.units == _unit_for(path.name)
    assert ch.total_mass == pytest.approx(73.0, rel=1e-9)
    # the feet and hands are recognised on both sides
    for seg in ("foot", "hand", "thigh", "shank"):
        assert ch.bodies_of(seg, side="left") and ch.bodies_of(seg, side="right"), seg
    # metres: pelvis height above the lowest joint is that of a person
    with torch.no_grad():
        fk = forward_kinematics(ch, m.tensor()[:: max(1, m.n_frames // 100)])
    p = fk.p.numpy()
    pelvis = np.median(p[:, 0, 1] - p[:, :, 1].min(axis=1))
    assert 0.6 < pelvis < 1.2, pelvis
    # legs have human length (Bandai's position channels replace the offset, not add to it)
    thigh = ch.body(ch.bodies_of("shank", side="left")[0]).offset
    assert 0.3 < np.linalg.norm(thigh) < 0.6


@pytest.mark.parametrize("path", mocap_params())
def test_round_trip_is_identical(path, tmp_path):
    a = load_bvh(path)
    out = tmp_path / "rt.bvh"
    write_bvh(a.motion, out)
    b = load_bvh(out)
    assert b.report.units == "m"
    assert a.character.body_names == b.character.body_names
    np.testing.assert_allclose(b.character.offsets, a.character.offsets, atol=1e-6)
    np.testing.assert_allclose(b.motion.q, a.motion.q, atol=1e-6)
    with torch.no_grad():
        pa = forward_kinematics(a.character, a.motion.tensor()).p
        pb = forward_kinematics(b.character, b.motion.tensor()).p
    assert (pa - pb).abs().max().item() < 1e-6


@needs_mocap
def test_bandai_euler_wrap_is_removed(tmp_path):
    from conftest import MOCAP
    path = MOCAP / "bandai1_kick_normal_001.bvh"
    raw = read_bvh_file(path).frames
    assert np.abs(np.diff(raw, axis=0)).max() > 300          # the file itself wraps
    imp = load_bvh(path)
    q = imp.motion.q
    quat_cols = [i for i, n in enumerate(imp.character.dof_names) if n.split(":")[1].startswith("q")]
    assert np.abs(np.diff(q[:, quat_cols], axis=0)).max() < 0.5   # continuous quaternions
    write_bvh(imp.motion, tmp_path / "k.bvh")
    rot = read_bvh_file(tmp_path / "k.bvh").frames[:, 3:]
    assert np.abs(np.diff(rot, axis=0)).max() < 180          # written Euler curves do not wrap


def _preset_motion(rng, name="adult-male", T=6):
    ch = preset(name)
    return Motion(ch, random_q(ch, rng, T, spread=0.3), 30.0)


@pytest.mark.parametrize("name", ["adult-male", "stiff-knee", "three-legged"])
def test_preset_motion_round_trip_into_the_preset(name, rng, tmp_path):
    m = _preset_motion(rng, name)
    write_bvh(m, tmp_path / "p.bvh")
    back = load_bvh(tmp_path / "p.bvh", character=m.character).motion
    with torch.no_grad():
        pa = forward_kinematics(m.character, m.tensor()).p
        pb = forward_kinematics(m.character, back.tensor()).p
    assert (pa - pb).abs().max().item() < 1e-6
    euler = [i for i, n in enumerate(m.character.dof_names) if ":r" in n]
    lo, hi = m.character.dof_bounds()
    np.testing.assert_allclose(back.q[:, euler], m.q[:, euler], atol=1e-6)


@pytest.mark.parametrize("name", ["adult-male", "three-legged"])
def test_our_own_bvh_read_without_its_character_gets_its_masses(name, rng, tmp_path):
    """Read back without the preset, our BVH's hierarchy names every segment (the shanks were
    taken for thighs, 5.7 kg instead of 3.2) and weighs it as the preset does (the same de
    Leva table and 73 kg); the three-legged creature's middle leg weighs as one of the pair
    (it weighed nothing). Only the foot's split with the toes differs (by bone length)."""
    m = _preset_motion(rng, name, T=3)
    write_bvh(m, tmp_path / "p.bvh")
    imp = load_bvh(tmp_path / "p.bvh")
    ours, back = m.character, imp.character
    assert not imp.report.unmapped and not imp.report.missing_segments
    assert [b.segment for b in back.bodies] == [b.segment for b in ours.bodies]
    feet = [b.name for b in ours.bodies if b.segment in ("foot", "toes")]
    for b in ours.bodies:
        if b.name not in feet:
            assert back.body(b.name).mass == pytest.approx(b.mass, rel=1e-9), b.name
    assert sum(back.body(f).mass for f in feet) == pytest.approx(sum(ours.body(f).mass for f in feet), rel=1e-9)


def test_independent_reader_agrees(rng, tmp_path):
    """bvhio (PyPI) reads our file and computes the same joint positions as our FK."""
    m = _preset_motion(rng, "child", T=5)
    out = tmp_path / "child.bvh"
    write_bvh(m, out)
    c = bvhio.readAsBvh(str(out))
    assert c.FrameCount == 5 and c.FrameTime == pytest.approx(1 / 30)
    root = bvhio.readAsHierarchy(str(out))
    names = [j.Name for j, _, _ in root.layout()]
    assert names == list(m.character.body_names)
    with torch.no_grad():
        fk = forward_kinematics(m.character, m.tensor()).p.numpy()
    for f in range(5):
        root.loadPose(f)
        for j, _, _ in root.layout():
            np.testing.assert_allclose(np.array(j.PositionWorld), fk[f, m.character.body_index(j.Name)],
                                       atol=2e-5)


def test_mismatched_character_names():
    ch = preset("adult-male")
    text = SMALL.replace("hips", "pelvis_x")
    p = "/tmp/_sm_small.bvh"
    open(p, "w").write(text)
    with pytest.raises(CharacterError, match="no joints named"):
        load_bvh(p, character=ch)


SMALL = """HIERARCHY
ROOT hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT l_leg
  {
    OFFSET 10 -5 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT l_shin
    {
      OFFSET 0 -45 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 -45 5
      }
    }
  }
  JOINT r_leg
  {
    OFFSET -10 -5 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 -90 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 95 0 0 0 0 10 0 0 5 0 0 1 2 3
1 96 0 0 0 0 20 0 0 10 0 0 1 2 3
2 97 0 0 0 0 30 0 0 15 0 0 1 2 3
"""


def test_small_file_parses_in_cm():
    bvh = parse_bvh(SMALL)
    assert [j.name for j in bvh.joints] == ["hips", "l_leg", "l_shin", "r_leg"]
    assert bvh.joints[3].rotation_order == "XYZ" and bvh.frames.shape == (3, 15)
    p = "/tmp/_sm_small_ok.bvh"
    open(p, "w").write(SMALL)
    imp = load_bvh(p)
    assert imp.report.units == "cm" and imp.motion.fps == 30.0
    assert imp.character.body("l_shin").offset == pytest.approx((0, -0.45, 0))


@pytest.mark.parametrize("edit,line,msg", [
    (lambda s: s.replace("  {\n    OFFSET 10 -5 0", "    OFFSET 10 -5 0", 1), 7, "expected '{'"),
    (lambda s: s.replace("CHANNELS 3 Zrotation Xrotation Yrotation\n    JOINT", "CHANNELS 4 Zrotation Xrotation Yrotation\n    JOINT", 1), 9, "channel names"),
    (lambda s: s.replace("1 96 0", "1 9x6 0"), 34, "non-numeric"),
    (lambda s: s.rsplit("\n", 2)[0] + "\n", 34, "truncated"),
    (lambda s: s.replace("Frames: 3", "Frames: 0"), 31, "at least one frame"),
    (lambda s: s.replace("Zrotation Xrotation Yrotation\n  JOINT", "Zrotation Xrotation Yrot\n  JOINT", 1), 5, "unknown channel"),
    (lambda s: s.replace("0 95 0 0 0 0 10 0 0 5 0 0 1 2 3", "0 95 0 0 0 0 10 0 0 5 0 0 1 2"), 33, "15 channels"),
    (lambda s: s.split("MOTION")[0], 29, "no MOTION"),
    (lambda s: s.replace("0.0333333", "-1"), 32, "positive"),
    (lambda s: s.replace("1 96 0", "1 nan 0"), 34, "non-finite"),
    (lambda s: s.replace("    }\n  }\n  JOINT r_leg", "    }\n  JOINT r_leg", 1), 29, "missing"),
])
def test_broken_files_raise_bvherror_with_line(edit, line, msg, tmp_path):
    bad = edit(SMALL)
    with pytest.raises(BVHError) as e:
        parse_bvh(bad, path="bad.bvh")
    assert msg.lower() in str(e.value).lower()
    assert e.value.line == line, (e.value.line, str(e.value))
    assert "bad.bvh" in str(e.value)


def test_unreadable_file(tmp_path):
    with pytest.raises(BVHError, match="cannot read"):
        read_bvh_file(tmp_path / "missing.bvh")
    (tmp_path / "bin.bvh").write_bytes(b"\xff\xfe\x00HIER")
    with pytest.raises(BVHError):
        read_bvh_file(tmp_path / "bin.bvh")


_mutation = st.tuples(st.sampled_from(["delete", "insert", "replace", "drop_line", "dup_line", "swap_token"]),
                      st.integers(0, 10_000), st.text(string.printable, min_size=1, max_size=4))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_mutation, min_size=1, max_size=4))
def test_mutated_files_parse_or_raise_bvherror(muts):
    text = SMALL
    for kind, pos, s in muts:
        lines = text.split("\n")
        if kind == "delete" and text:
            i = pos % len(text)
            text = text[:i] + text[i + len(s):]
        elif kind == "insert":
            i = pos % (len(text) + 1)
            text = text[:i] + s + text[i:]
        elif kind == "replace" and text:
            i = pos % len(text)
            text = text[:i] + s + text[i + len(s):]
        elif kind == "drop_line" and lines:
            del lines[pos % len(lines)]
            text = "\n".join(lines)
        elif kind == "dup_line" and lines:
            i = pos % len(lines)
            lines.insert(i, lines[i])
            text = "\n".join(lines)
        elif kind == "swap_token":
            toks = text.split(" ")
            if len(toks) > 1:
                i = pos % (len(toks) - 1)
                toks[i], toks[i + 1] = toks[i + 1], toks[i]
                text = " ".join(toks)
    try:
        parse_bvh(text)
    except BVHError:
        pass


@needs_mocap
def test_cmu_clip_com_height():
    from conftest import MOCAP
    imp = load_bvh(MOCAP / "cmu_01_01_forward_jumps.bvh")
    with torch.no_grad():
        C = center_of_mass(imp.character, imp.motion.tensor()[1:]).numpy()
    # a standing adult's COM is roughly 0.55 of stature above the floor; the clip's floor is y~0
    assert 0.75 < np.median(C[:, 1]) < 1.1


GROUND_ROOT = """HIERARCHY
ROOT ground
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT hips
  {
    OFFSET 0 0 0
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT l_leg
    {
      OFFSET 10 -5 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 -90 0
      }
    }
    JOINT r_leg
    {
      OFFSET -10 -5 0
      CHANNELS 3 Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 -90 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
50 0 0 0 0 90 10 95 0 0 0 0 0 0 0 0 0 0
50 0 0 0 0 90 20 96 0 0 0 0 0 0 0 0 0 0
50 0 0 0 0 90 30 97 0 0 0 0 0 0 0 0 0 0
"""


def test_a_turned_ground_root_folds_into_the_pelvis(tmp_path):
    """Bandai-style files: the ground root's turn applies to the pelvis translation, in the
    poses and in the built character's rest position alike."""
    p = tmp_path / "g.bvh"
    p.write_text(GROUND_ROOT)
    imp = load_bvh(p)
    assert imp.report.merged_root == "ground" and imp.report.units == "cm"
    # ground at x = 50 cm turned 90 deg about y: the pelvis at (10, 95, 0) lands at (50, 95, -10)
    np.testing.assert_allclose(imp.motion.q[0, :3], [0.5, 0.95, -0.1], atol=1e-12)
    np.testing.assert_allclose(imp.character.bodies[0].offset, imp.motion.q[0, :3], atol=1e-12)
