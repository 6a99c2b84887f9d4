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
