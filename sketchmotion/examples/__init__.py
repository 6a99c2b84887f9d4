"""The paper's examples as sketch files (``sketchmotion examples`` lists them)."""
from importlib import resources
from pathlib import Path


def example_names() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files(__package__).iterdir() if p.name.endswith(".json"))


def example_path(name: str) -> Path:
    p = resources.files(__package__).joinpath(f"{name}.json")
    if not p.is_file():
        raise KeyError(f"no example {name!r}; examples: {', '.join(example_names())}")
    return Path(str(p))


def example_passes(name: str) -> list[Path]:
    """The keys files of an example's later passes (:func:`sketchmotion.synthesis.refine`), in
    order: ``passes/<name>.json``, then ``passes/<name>.2.json`` ...; [] for none."""
    d = resources.files(__package__).joinpath("passes")
    if not d.is_dir():
        return []
    found = [p for p in d.iterdir() if p.name == f"{name}.json" or (p.name.startswith(f"{name}.") and p.name.endswith(".json"))]
    return [Path(str(p)) for p in sorted(found, key=lambda p: (p.name != f"{name}.json", p.name))]
