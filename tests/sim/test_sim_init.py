"""The package face of `sim`: lazily imported public names and the docstring's example."""

from __future__ import annotations

import importlib
import subprocess
import sys

import sim


def test_every_public_name_is_its_module_object():
    for name in sim.__all__[1:]:
        owner = importlib.import_module(sim._EXPORTS[name])
        assert getattr(sim, name) is getattr(owner, name), name
    assert set(sim.__all__[1:]) <= set(dir(sim))


def test_importing_the_package_loads_neither_trimesh_nor_torch():
    code = "import sys, sim; sim.__version__; print('trimesh' in sys.modules, 'torch' in sys.modules, 'embreex' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False", "False"]


def test_an_unknown_name_is_an_attribute_error():
    try:
        sim.no_such_name
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("expected AttributeError")


def test_the_docstring_example_runs(docstring_example, capsys):
    exec(compile(docstring_example(sim), "sim.__doc__", "exec"), {})
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and lines[0].startswith("[")
