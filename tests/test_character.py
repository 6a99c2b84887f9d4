import dataclasses
import json

import numpy as np
import pytest

from sketchmotion.character import (PRESETS, Character, character_from_dict, character_to_dict,
                                    load_character, preset, save_character, standing_height)
from sketchmotion.character.deleva import segment
from sketchmotion.errors import CharacterError, CharacterFileError


@pytest.mark.parametrize("name,dofs,quat_joints,euler", [
    ("adult-male", 51, 8, 16), ("adult-female", 51, 8, 16), ("child", 51, 8, 16),
    ("stiff-knee", 50, 8, 15), ("three-legged", 58, 9, 19)])
def test_preset_dof_layout(name, dofs, quat_joints, euler):
    ch = preset(name)
    k = ch.count_dofs()
    assert ch.n_dofs == dofs == len(ch.dof_names)
    assert k["translations"] == 3 and k["quaternion_joints"] == quat_joints and k["euler_angles"] == euler
    assert ch.dof_names[:7] == tuple(f"pelvis:{c}" for c in ("tx", "ty", "tz", "qw", "qx", "qy", "qz"))


def test_adult_male_masses_follow_de_leva():
    ch = preset("adult-male")
    assert ch.total_mass == pytest.approx(73.0, rel=1e-12)
    assert ch.body("l_thigh").mass == pytest.approx(0.1416 * 73.0, rel=1e-9)
    assert ch.body("head").mass == pytest.approx(0.0694 * 73.0, rel=1e-9)
    assert ch.body("pelvis").mass + ch.body("abdomen").mass + ch.body("thorax").mass == \
        pytest.approx(0.4346 * 73.0, rel=1e-9)
    # thigh COM at 40.95 % of the (height-scaled) thigh length from the hip
    L = ch.body("l_shank").offset[1]
    assert ch.body("l_thigh").com[1] / L == pytest.approx(0.4095, rel=1e-9)
    # foot + toes reproduce de Leva's foot: mass and combined COM 44.15 % from the heel
    foot, toes = ch.body("l_foot"), ch.body("l_toes")
    assert foot.mass + toes.mass == pytest.approx(0.0137 * 73.0, rel=1e-9)
    c = (foot.mass * np.array(foot.com) + toes.mass * (np.array(toes.offset) + toes.com)) / (foot.mass + toes.mass)
    heel = dict(foot.sites)["l_heel"][2]
    tip = np.array(toes.offset)[2] + dict(toes.sites)["l_toe_tip"][2]
    assert (c[2] - heel) / (tip - heel) == pytest.approx(0.4415, rel=1e-9)


def test_height_and_weight_scale():
    big = preset("adult-male", height=1.90, weight=90.0)
    assert big.total_mass == pytest.approx(90.0)
    assert standing_height(big) == pytest.approx(1.90, rel=0.01)
    assert standing_height(preset("adult-male")) == pytest.approx(1.741, rel=0.01)


def test_child_proportions():
    adult, child = preset("adult-male"), preset("child")
    assert child.total_mass == pytest.approx(23.0)
    head_frac = lambda c: c.body("head").mass / c.total_mass  # noqa: E731
    leg_frac = lambda c: -(c.body("l_shank").offset[1] + c.body("l_foot").offset[1]) / standing_height(c)  # noqa
    assert head_frac(child) > 1.3 * head_frac(adult)
    assert leg_frac(child) < leg_frac(adult)
    assert child.body("head").offset[1] > 0


def test_stiff_knee_and_three_legs():
    sk = preset("stiff-knee")
    assert sk.body("l_shank").joint.type == "fixed" and "l_shank:rx" not in sk.dof_names
    assert "r_shank:rx" in sk.dof_names
    tl = preset("three-legged")
    assert len(tl.bodies_of("thigh")) == 3 and tl.total_mass == pytest.approx(73.0)


def test_character_is_immutable():
    ch = preset("adult-male")
    with pytest.raises(dataclasses.FrozenInstanceError):
        ch.name = "x"
    with pytest.raises(dataclasses.FrozenInstanceError):
        ch.bodies[0].mass = 1.0


def test_inertias_positive_definite_and_geometry_contains_com():
    for name in PRESETS:
        ch = preset(name)
        for b in ch.bodies:
            assert np.linalg.eigvalsh(np.array(b.inertia)).min() > 0, b.name
            assert b.distance(np.array(b.com)) <= 0.02, b.name   # the COM lies in (or at) the body


def test_dof_bounds():
    ch = preset("adult-male")
    lo, hi = ch.dof_bounds()
    k = ch.dof_index("l_shank:rx")
    assert lo[k] == pytest.approx(-0.05) and hi[k] == pytest.approx(2.6)
    assert lo[3] == -1 and hi[3] == 1 and np.isinf(lo[0])
    q0 = ch.default_q()
    assert np.all(q0 >= lo) and np.all(q0 <= hi)


def test_json_round_trip(tmp_path):
    for name in PRESETS:
        ch = preset(name)
        p = tmp_path / f"{name}.json"
        save_character(ch, p)
        back = load_character(p)
        assert character_to_dict(back) == character_to_dict(ch)
        assert back.n_dofs == ch.n_dofs
    with pytest.raises(CharacterError, match="give a .json path"):      # TOML is read only
        save_character(ch, tmp_path / "c.toml")
    assert not (tmp_path / "c.toml").exists()


def test_toml_character(tmp_path):
    p = tmp_path / "stick.toml"
    p.write_text("""
name = "stick"
[[bodies]]
name = "base"
joint = { type = "free" }
mass = 2.0
inertia = [0.1, 0.1, 0.1]
[[bodies]]
name = "arm"
parent = "base"
offset = [0, 0.5, 0]
joint = { type = "euler", axes = "x", lower = [-1.0], upper = [1.0] }
mass = 1.0
inertia = [0.02, 0.001, 0.02]
""")
    ch = load_character(p)
    assert ch.n_dofs == 8 and ch.total_mass == 3.0


@pytest.mark.parametrize("mutate,field", [
    (lambda d: d["bodies"][2]["joint"].update(type="slider"), "bodies[2].joint.type"),
    (lambda d: d["bodies"][1].update(mass="heavy"), "bodies[1].mass"),
    (lambda d: d["bodies"][3].update(offset=[0, 1]), "bodies[3].offset"),
    (lambda d: d["bodies"][4].update(inertia=[[1, 0, 0], [0, 1, 0]]), "bodies[4].inertia"),
    (lambda d: d["bodies"][5].update(segment="tail"), "bodies[5].segment"),
    (lambda d: d["bodies"][6].update(colour="red"), "bodies[6].colour"),
    (lambda d: d.update(name=""), "name"),
])
def test_schema_errors_name_field_and_file(tmp_path, mutate, field):
    d = character_to_dict(preset("adult-male"))
    mutate(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    with pytest.raises(CharacterFileError) as e:
        load_character(p)
    assert str(p) in str(e.value) and field in str(e.value)
    assert e.value.field == field


def test_invalid_structures():
    d = character_to_dict(preset("adult-male"))
    d["bodies"][3]["parent"] = "nobody"
    with pytest.raises(CharacterFileError, match="parent 'nobody'"):
        character_from_dict(d, path="x.json")
    with pytest.raises(CharacterFileError, match="not valid"):
        p = "/tmp/_sm_bad.json"
        open(p, "w").write("{nope")
        load_character(p)
    with pytest.raises(CharacterError, match="unknown preset"):
        preset("dragon")
    with pytest.raises(CharacterError):
        preset("adult-male", height=-1)
    with pytest.raises(CharacterError, match="no body"):
        preset("adult-male").body("tail")


def test_deleva_table_sums_to_one():
    segs = ["head", "trunk"] + ["upper_arm", "forearm", "hand", "thigh", "shank", "foot"] * 2
    assert sum(segment(s, "male").mass_fraction for s in segs) == pytest.approx(1.0, abs=1e-4)
    assert isinstance(preset("adult-female"), Character)
