"""The package face of `nlos`: lazily imported public names and the docstring's example."""

from __future__ import annotations

import importlib
import subprocess
import sys

import nlos
from nlos.cli import main


def test_every_public_name_is_its_module_object():
    for name in nlos.__all__[1:]:
        owner = importlib.import_module(nlos._EXPORTS[name])
        assert getattr(nlos, name) is getattr(owner, name), name


def test_importing_the_package_does_not_load_torch():
    code = "import sys, nlos; print('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"


def test_the_docstring_example_runs_on_a_trained_run(docstring_example, tiny_dataset, tiny_train_toml, tmp_path, monkeypatch,
                                                     capsys):
    config = tmp_path / "tiny.toml"
    config.write_text(tiny_train_toml)
    assert main(["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "runs" / "quick"), "--config", str(config)]) == 0
    (tmp_path / "data").symlink_to(tiny_dataset)
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    exec(compile(docstring_example(nlos), "nlos.__doc__", "exec"), {})
    assert capsys.readouterr().out.strip()
