"""Every module imports on its own, first, in a fresh interpreter: an import cycle shows only
when the wrong module of the cycle is imported first (as ``import nlos.closedloop`` once did)."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import pytest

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
