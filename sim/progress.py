"""The progress protocol of every long run: ``progress(iterable, total=, desc=)`` returns the
iterable, wrapped (a tqdm bar, a log line per item, or nothing). The caller passes it down; the
library draws no bar of its own."""

from __future__ import annotations

from typing import Iterable, Protocol, TypeVar

__all__ = ["Progress", "silent", "prefixed"]

T = TypeVar("T")


class Progress(Protocol):
    """Wraps an iterable of ``total`` items of the stage ``desc``."""

    def __call__(self, iterable: Iterable[T], total: int, desc: str) -> Iterable[T]: ...


def silent(iterable: Iterable[T], total: int, desc: str) -> Iterable[T]:
    """No progress shown."""
    return iterable


def prefixed(progress: Progress, prefix: str) -> Progress:
    """``progress`` with every stage's name prefixed (a sub-run's stages inside a larger run)."""
    return lambda iterable, total, desc: progress(iterable, total=total, desc=f"{prefix}{desc}")
