"""The documentation site builds from docs/ with warnings as errors (as ``make docs``), with an
API page read from the docstrings and the tutorials rendered."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_docs_build_without_warnings(tmp_path):
    out = subprocess.run([sys.executable, "-m", "sphinx", "-E", "-W", "--keep-going", "-q", "-b", "html",
                          str(ROOT / "docs"), str(tmp_path)], capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-4000:]
    api = (tmp_path / "api.html").read_text()
    # the API page holds the term kinds' classes and the solver's entry, from their docstrings
    for name in ("ContactPoint", "FlightSpin", "MassDisplacement", "SolveResult", "character_to_mjcf"):
        assert f'<span class="pre">{name}</span>' in api, name
    assert "Term kind" in api or "term kind" in api
    for nb in ("01_sketch_to_motion", "02_motion_capture", "03_interactive"):
        assert (tmp_path / "tutorials" / f"{nb}.html").stat().st_size > 10_000
    assert "adding a term kind" in (tmp_path / "contributing.html").read_text()
