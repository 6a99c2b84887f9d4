"""The import graph (every import, those inside functions too): the contracts of pyproject.toml
hold (import-linter), and no two of the package's parts import each other, directly or round
a circle."""
import subprocess
import sys
from pathlib import Path

import grimp

ROOT = Path(__file__).resolve().parents[1]


def test_the_import_contracts_hold():
    lint = Path(sys.executable).with_name("lint-imports")
    out = subprocess.run([str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert "3 kept, 0 broken" in out.stdout


def _circles(graph: dict) -> list:
    """The strongly connected parts of more than one node (Tarjan)."""
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = []
            while True:
                w = stack.pop()
                on.discard(w)
                part.append(w)
                if w == v:
                    break
            if len(part) > 1:
                out.append(sorted(part))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circles():
    g = grimp.build_graph("sketchmotion", cache_dir=None)
    modules = sorted(g.modules)
    by_module = {m: g.find_modules_directly_imported_by(m) for m in modules}
    assert _circles(by_module) == []
    # the parts (sketchmotion.X): none imports another that imports it back
    part = lambda m: ".".join(m.split(".")[:2])  # noqa: E731
    parts: dict = {}
    for m, deps in by_module.items():
        parts.setdefault(part(m), set()).update(part(d) for d in deps if part(d) != part(m))
    assert _circles(parts) == []
    assert _circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]     # the check itself
