"""Where a result comes from: the git commit of the code and the versions of what it ran on.

Every results file (benchmark JSON, ``nlos bench``'s ``summary.json``) records these.
"""

from __future__ import annotations

import functools
import platform
import subprocess
from importlib import metadata
from pathlib import Path

__all__ = ["git_commit", "versions", "PACKAGES"]

#: Distributions whose versions a result records.
PACKAGES = ("nlos-radar", "numpy", "scipy", "torch", "scikit-learn", "trimesh", "embreex", "shapely", "gymnasium")


def git_commit(path: str | Path | None = None) -> str:
    """The commit checked out where the code lives (``path``: any file or folder in the
    checkout; default this package's), with ``+dirty`` when tracked files are modified;
    ``"unknown"`` outside a git checkout (an installed wheel).

    Read once per process and folder: a long run that asks at its start records the code it runs,
    not a later commit or the figures it has written on the way."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    return _commit(where if where.is_dir() else where.parent)


@functools.lru_cache(maxsize=None)
def _commit(where: Path) -> str:
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=where, capture_output=True,
                               text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return commit + ("+dirty" if dirty else "")


def versions() -> dict[str, str]:
    """Python and the installed versions of :data:`PACKAGES` (absent ones left out)."""
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out
