"""Characters: the constant model (bodies, joints, DOF layout, mass, geometry) and its presets."""
from .fileformat import character_from_dict, character_to_dict, load_character, save_character
from .model import Body, Box, Capsule, Character, Joint, standing_height
from .presets import PRESETS, build_human, preset


def resolve_character(spec) -> Character:
    """A Character from a preset name, a character file (.json/.toml) or a Character."""
    from pathlib import Path

    from ..errors import CharacterError

    if isinstance(spec, Character):
        return spec
    spec = str(spec)
    if spec in PRESETS:
        return preset(spec)
    p = Path(spec)
    if p.suffix.lower() in (".json", ".toml"):
        return load_character(p)
    raise CharacterError(f"{spec!r} is neither a preset ({', '.join(PRESETS)}) nor a .json/.toml character file")


__all__ = ["Body", "Box", "Capsule", "Character", "Joint", "PRESETS", "build_human", "preset",
           "load_character", "save_character", "character_from_dict", "character_to_dict",
           "resolve_character", "standing_height"]
