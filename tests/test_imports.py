"""Every module imports on its own, first, in a fresh interpreter: an import cycle shows only
when the wrong module of the cycle is imported first (as ``import nlos.closedloop`` once did);
and no module reaches itself through the imports it makes (a circle that imports fine today
breaks with the next import moved to the top of a file)."""

from __future__ import annotations

import ast
import pkgutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

import nlos
import sim


def _modules() -> list[str]:
    names = []
    for package in (sim, nlos):
        names += [m.name for m in pkgutil.walk_packages(package.__path__, prefix=f"{package.__name__}.")
                  if not m.name.endswith(".__main__")]  # that one runs the command line
    return sorted(names)


def test_the_walk_finds_the_modules():
    assert {"sim.env", "nlos.closedloop", "nlos.bench.run", "nlos.bench.report"} <= set(_modules())


@pytest.mark.slow
def test_every_module_imports_first():
    # one interpreter per module: a module imported first is the case a cycle breaks
    code = ("import importlib, subprocess, sys\n"
            "bad = []\n"
            "for name in sys.argv[1:]:\n"
            "    r = subprocess.run([sys.executable, '-c', f'import {name}'], capture_output=True, text=True)\n"
            "    if r.returncode:\n"
            "        bad.append(name + ': ' + r.stderr.strip().splitlines()[-1])\n"
            "print('\\n'.join(bad))\n")
    out = subprocess.run([sys.executable, "-c", code, *_modules()], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The project modules ``name`` (its file ``path``) imports anywhere in its body, function
    bodies included, ``if TYPE_CHECKING:`` blocks left out (they never run)."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
            for child in node.body for n in ast.walk(child)}
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            # `from pkg import sub` names a module when pkg.sub is one
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        out |= {t for t in targets if t in known and t != name}
    return out


def test_no_import_circle():
    files = {}
    for package in (sim, nlos):
        root = Path(package.__path__[0])
        for path in root.rglob("*.py"):
            rel = path.relative_to(root.parent).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            files[".".join(parts)] = path
    names = sorted(files)
    index = {n: i for i, n in enumerate(names)}
    edges = [(index[a], index[b]) for a in names for b in _imports(a, files[a], set(names))]
    assert ("nlos.train", "nlos.models") in {(names[a], names[b]) for a, b in edges}  # the graph sees relative imports
    graph = csr_matrix((np.ones(len(edges)), ([a for a, _ in edges], [b for _, b in edges])), shape=(len(names),) * 2)
    _, component = connected_components(graph, directed=True, connection="strong")
    circles = [sorted(n for n, c in zip(names, component) if c == k) for k in set(component) if (component == k).sum() > 1]
    assert circles == [], circles
