"""Which dataset a directory holds, and who may write into it.

A dataset directory is owned by its manifest: the seed, configuration hash and plan that made
every scenario file in it. A generation takes a lock file while it writes, claims the directory
only when it is empty or holds the same dataset (or a shorter plan of it), and rewrites the
manifest atomically as scenarios complete.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import shutil
import socket
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Sequence

from .dataset import MANIFEST, SCENARIO_FILE, DatasetError, read_manifest, read_scenario, write_manifest
from .plan import GrowingPlan, PlannedScenario

__all__ = ["LOCK", "GenerationInterrupted", "scenario_name", "entry", "identity", "is_complete", "make_directory", "dataset_lock", "claim", "clear",
           "remove_temporary", "Manifest"]

# temporary files of atomic writes (sim.dataset) whose writer died before renaming them
_TEMPORARY_FILE = re.compile(r"\.(scenario_\d{5,}\.npz|manifest\.json)\.tmp-\d+")
#: The lock file a generation holds in its dataset directory.
LOCK = ".nlos-generate.lock"


def scenario_name(index: int) -> str:
    """The file name of scenario ``index``."""
    return f"scenario_{index:05d}.npz"


def entry(meta: dict, name: str) -> dict:
    """A scenario's manifest entry, from its file's meta."""
    return {k: meta[k] for k in ("index", "split", "ego", "layout", "family", "frames", "points")} | {"file": name}


def _plan_identity(plan: Sequence[PlannedScenario]) -> dict:
    """A :class:`GrowingPlan`'s identity, or an explicit list of entries as itself."""
    if isinstance(plan, GrowingPlan):
        return plan.identity()
    return {"kind": "explicit", "scenarios": [dataclasses.asdict(p) for p in plan]}


def identity(seed: int, digest: str, plan: Sequence[PlannedScenario]) -> dict:
    """What a dataset directory is: every file in it was made with this seed, configuration and plan."""
    return {"seed": seed, "config_hash": digest, "plan": _plan_identity(plan)}


def _planned(plan: Sequence[PlannedScenario]) -> Callable[[int], bool]:
    """Whether a scenario index belongs to the plan (a :class:`GrowingPlan` holds ``0 .. len - 1``)."""
    if isinstance(plan, GrowingPlan):
        return lambda i: i < len(plan)
    indices = {p.index for p in plan}
    return indices.__contains__


def is_complete(path: Path, seed: int, digest: str, planned: PlannedScenario) -> dict | None:
    """The meta of an existing, readable file made with this seed and configuration for this plan
    entry (same index, ego condition, split and planned layout), else None."""
    if not path.exists():
        return None
    try:
        with read_scenario(path) as f:
            meta = f.meta
    except DatasetError:
        return None
    same = (meta.get("seed") == seed and meta.get("config_hash") == digest and meta.get("index") == planned.index
            and meta.get("ego") == planned.ego and meta.get("split") == planned.split
            and planned.layout in (None, meta.get("layout")))
    return meta if same else None


class GenerationInterrupted(Exception):
    """Ctrl-C stopped a generation: ``done`` of ``total`` scenarios are complete in ``out`` (only
    complete files are left; running the same generation again resumes)."""

    def __init__(self, out: Path, done: int, total: int):
        super().__init__(f"{out}: interrupted with {done} of {total} scenarios complete; run the same command again to resume")
        self.out, self.done, self.total = out, done, total


def _lock_holder(path: Path) -> dict | None:
    try:
        holder = json.loads(path.read_text())
        return holder if isinstance(holder, dict) else None
    except (OSError, ValueError):
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextmanager
def dataset_lock(out: Path) -> Iterator[None]:
    """Hold ``out/.nlos-generate.lock`` (exclusive creation) while writing into ``out``; a lock left
    by a process that is gone (same host, no such pid) is taken over."""
    path = out / LOCK
    me = {"pid": os.getpid(), "host": socket.gethostname()}
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = _lock_holder(path)
            stale = holder is not None and holder.get("host") == me["host"] and not _alive(int(holder.get("pid", -1)))
            if stale:
                path.unlink(missing_ok=True)
                continue
            who = f"pid {holder.get('pid')} on {holder.get('host')}" if holder else "another process"
            raise DatasetError(f"{out}: another generation ({who}) is writing into it; wait for it to finish, or remove "
                               f"{path} if no such process runs") from None
        except OSError as exc:
            raise DatasetError(f"{out}: cannot write into the directory: {exc.strerror}") from None
        with os.fdopen(fd, "w") as fh:
            json.dump(me, fh)
        break
    try:
        yield
    finally:
        path.unlink(missing_ok=True)


def make_directory(out: Path, need: Callable[[int], int], force: bool) -> None:
    """Create ``out`` for a generation whose remaining files take ``need(present)`` bytes
    (``present``: the scenario files already there), and refuse it (unless ``force``) where they
    would not fit the free space; a refused generation leaves no directory behind."""
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out}: not a directory")
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DatasetError(f"{out}: cannot create the directory: {exc.strerror}") from None
    present = sum(1 for p in out.iterdir() if SCENARIO_FILE.fullmatch(p.name))
    bytes_needed, free = need(present), shutil.disk_usage(out).free
    if bytes_needed > free and not force:
        if created:
            out.rmdir()
        raise DatasetError(f"{out}: the scenarios still to generate need about {bytes_needed / 1e9:.1f} GB, and it has "
                           f"{free / 1e9:.1f} GB free; generate fewer (--scenarios), free space, or use --force to start anyway")


def _ours(name: str, planned: Callable[[int], bool]) -> bool:
    """Whether a file name is one a generation of these planned indices writes."""
    m = SCENARIO_FILE.fullmatch(name)
    return name == MANIFEST or (m is not None and planned(int(m.group(1)))) or _TEMPORARY_FILE.fullmatch(name) is not None


def claim(out: Path, identity: dict, plan: Sequence[PlannedScenario]) -> str | None:
    """Why ``out`` may not take a generation of ``identity`` and ``plan`` (None: it may)."""
    names = sorted(p.name for p in out.iterdir() if p.name != LOCK)
    if not names:
        return None
    if MANIFEST not in names:
        return f"it holds files ({', '.join(names[:3])}{', ...' if len(names) > 3 else ''}) but no {MANIFEST}, so no dataset owns them"
    try:
        manifest = read_manifest(out, require_complete=False)
    except DatasetError as exc:
        return f"its {MANIFEST} is not one nlos generate wrote ({exc})"
    differs = [f"{k} {manifest.get(k)!r} (this run: {v!r})" for k, v in identity.items() if manifest.get(k) != v]
    if differs:
        return "it was made with " + ", ".join(differs)
    planned = int(manifest.get("total", len(manifest["scenarios"])))
    if planned > len(plan):
        return f"it holds a plan of {planned} scenarios and this one has {len(plan)} (the rest would be orphaned); plan {planned} or more"
    unknown = [n for n in names if not _ours(n, _planned(plan))]
    if unknown:
        return f"it holds files its manifest does not know ({', '.join(unknown[:3])}{', ...' if len(unknown) > 3 else ''})"
    return None


def clear(out: Path) -> None:
    """Remove what a generation writes (scenario files, the manifest, temporary files); other
    files are left alone."""
    for p in out.iterdir():
        if SCENARIO_FILE.fullmatch(p.name) or p.name == MANIFEST or _TEMPORARY_FILE.fullmatch(p.name):
            p.unlink()


def remove_temporary(out: Path) -> None:
    """Remove the temporary files of writers that died before renaming them."""
    for p in out.iterdir():
        if _TEMPORARY_FILE.fullmatch(p.name):
            p.unlink()


class Manifest:
    """The dataset's manifest, rewritten (atomically) as scenarios complete: at most every few
    seconds, and once more at the end with ``complete`` set."""

    def __init__(self, out: Path, header: dict):
        self.out, self.header = out, header
        self.entries: dict[int, dict] = {}
        self.written = -math.inf

    def add(self, entry: dict) -> None:
        self.entries[entry["index"]] = entry
        if time.monotonic() - self.written > 5.0:
            self.write(complete=False)

    def write(self, complete: bool) -> None:
        write_manifest(self.out, {**self.header, "complete": complete}, self.entries.values())
        self.written = time.monotonic()
