"""The built wheel works on its own: installed into a fresh virtual environment (dependencies
borrowed from this one through a path entry, the project only from the wheel) it generates a
scenario of the built-in scenes and reports on it, run from outside the checkout."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*cmd, cwd: Path) -> str:
    done = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True)
    assert done.returncode == 0, f"{cmd}: {done.stdout}\n{done.stderr}"
    return done.stdout


@pytest.mark.slow
def test_wheel_in_a_fresh_venv_generates_and_reports(tmp_path):
    # built from a copy: an in-tree build would leave build/ and *.egg-info in the checkout
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in ("sim", "nlos", "scenes"):
        shutil.copytree(ROOT / name, src / name, symlinks=True, ignore=shutil.ignore_patterns("__pycache__"))
    _run(sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", tmp_path / "dist", src, cwd=tmp_path)
    (wheel,) = (tmp_path / "dist").glob("nlos_radar-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for required in ("sim/scenes/b1.toml", "sim/scenes/b2.toml", "nlos/datasets/__init__.py", "nlos/baselines/__init__.py",
                     "nlos/bench/__init__.py", "sim/py.typed"):
        assert required in names, required

    venv = tmp_path / "venv"
    _run(sys.executable, "-m", "venv", "--without-pip", venv, cwd=tmp_path)
    py = venv / "bin" / "python"
    site = Path(_run(py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])", cwd=tmp_path).strip())
    # the dependencies of this environment, as a plain path entry: its editable install of the
    # project is not activated that way, so `sim` and `nlos` can only come from the wheel
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run(sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--quiet", wheel, cwd=tmp_path)

    work = tmp_path / "elsewhere"
    work.mkdir()
    where = _run(py, "-c", "import sim, nlos; print(sim.__file__); print(nlos.__file__)", cwd=work).split()
    assert all(Path(p).is_relative_to(venv) for p in where), where
    nlos = venv / "bin" / "nlos"
    assert "nlos-radar" in _run(nlos, "--version", cwd=work)
    _run(nlos, "generate", "--out", "data", "--scenarios", "1", cwd=work)
    report = json.loads(_run(nlos, "stats", "data", "--json", cwd=work))
    assert report["scenarios"] == 1 and report["frames"] > 0 and report["points"] > 0
