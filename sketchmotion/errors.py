"""Exceptions raised where bad input enters sketchmotion (files, sketches, the public API)."""


class SketchmotionError(Exception):
    """Base class of every error that sketchmotion raises on purpose."""


class BVHError(SketchmotionError, ValueError):
    """A BVH file is malformed. The message starts with the file and line number."""

    def __init__(self, message: str, line: int | None = None, path: str | None = None):
        self.line = line
        self.path = path
        where = []
        if path:
            where.append(str(path))
        if line is not None:
            where.append(f"line {line}")
        super().__init__((": ".join(where) + ": " if where else "") + message)


class CharacterFileError(SketchmotionError, ValueError):
    """A character file does not follow the schema; names the file and the field."""

    def __init__(self, message: str, field: str | None = None, path: str | None = None):
        self.field = field
        self.path = path
        prefix = f"{path}: " if path else ""
        if field:
            prefix += f"{field}: "
        super().__init__(prefix + message)


class SketchError(SketchmotionError, ValueError):
    """A sketch (keyframes) is invalid: unknown DOF, frame out of range, bad file."""


class DetectionError(SketchmotionError, ValueError):
    """Bad input to constraint detection (too few frames, unknown part, bad parameter, a file
    that is not a detection)."""


class CharacterError(SketchmotionError, ValueError):
    """A character is built or used inconsistently (unknown preset, body, DOF count)."""


class RenderError(SketchmotionError, RuntimeError):
    """Offscreen rendering is not available; the message says what to install."""
