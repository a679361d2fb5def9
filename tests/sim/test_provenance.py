"""Where a result comes from: the commit is the one a run started on."""

from __future__ import annotations

import subprocess

from sim.provenance import git_commit


def _git(cwd, *args) -> str:
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=cwd, check=True,
                          capture_output=True, text=True).stdout.strip()


def test_the_commit_is_read_once_per_process(tmp_path):
    _git(tmp_path, "init", "-q")
    (tmp_path / "a.txt").write_text("1")
    _git(tmp_path, "add", "a.txt")
    _git(tmp_path, "commit", "-qm", "one")
    first = _git(tmp_path, "rev-parse", "HEAD")
    assert git_commit(tmp_path) == first
    # what a long run writes or commits after it started does not change the commit it records
    (tmp_path / "a.txt").write_text("2")
    _git(tmp_path, "commit", "-qam", "two")
    assert _git(tmp_path, "rev-parse", "HEAD") != first
    assert git_commit(tmp_path) == first
    assert git_commit(tmp_path / "a.txt") == first  # a file names its folder


def test_outside_a_checkout_it_is_unknown(tmp_path):
    assert git_commit(tmp_path) == "unknown"
