"""Command-line interface: ``nlos <command>`` (also ``python -m nlos``).

Every argument is checked when parsed (ranges, finiteness, file kinds); a flag that sets a
configuration field takes its type, range, choices and help from the field's schema
(:mod:`nlos.cli.args`). Known errors (bad configuration, data or runs, files that cannot be read
or written) print one line and exit with status 2; Ctrl-C (or SIGTERM, as a job scheduler or
``kill`` sends) exits with 130 after saying how to resume, the lock and only complete files left
behind; a closed pipe (``| head``) exits quietly. Anything else is a bug and keeps its traceback.

One module per command group: :mod:`~nlos.cli.scenes` (scene, paths, view), :mod:`~nlos.cli.data`
(generate, stats), :mod:`~nlos.cli.model` (train, evaluate, ablate) and
:mod:`~nlos.cli.evaluation` (bench, sweep, closedloop).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Iterable

from sim.dataset import DatasetError
from sim.schema import ConfigError

from ..checkpoint import RunError
from . import data, evaluation, model, scenes
from .args import Interrupted, Parser

__all__ = ["main", "build_parser"]

#: Every command: name -> (help, the function adding its arguments, its handler).
COMMANDS = {**scenes.COMMANDS, **data.COMMANDS, **model.COMMANDS, **evaluation.COMMANDS}


def build_parser(commands: Iterable[str] | None = None) -> Parser:
    """The parser of every command, with the arguments of ``commands`` (None: all) built; the
    others are only listed, so that a command imports no more than it needs."""
    from .. import __version__

    parser = Parser(prog="nlos", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"nlos-radar {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for name, (text, arguments, handler) in COMMANDS.items():
        p = sub.add_parser(name, help=text)
        if commands is None or name in commands:
            arguments(p)
        p.set_defaults(func=handler)
    return parser


def _glue_coordinates(argv: list[str]) -> list[str]:
    """Let ``--from -8,-1`` through: argparse would take ``-8,-1`` for an option."""
    out, i = [], 0
    while i < len(argv):
        if argv[i] in ("--from", "--to") and i + 1 < len(argv):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


#: Errors of the input or the machine, not of the program: one line, status 2 (OSError: a
#: missing, read-only or full place to read or write, stdout included).
_KNOWN = (ConfigError, DatasetError, RunError, OSError)


def _known() -> tuple[type, ...]:
    from sim.executors import ClusterError
    from sim.scenario import ScenarioError

    return (*_KNOWN, ClusterError, ScenarioError)


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.filename}: {exc.strerror}" if exc.filename is not None else f"cannot write the output: {exc.strerror}"
    return " ".join(str(exc).split())


def _terminated(signum, frame) -> None:
    # SIGTERM ends a command as Ctrl-C does: its cleanup (the dataset lock, the workers) runs
    raise KeyboardInterrupt


def _drop_stdout() -> None:
    # what stdout still buffers would fail again at exit (a closed pipe, a full disk)
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):  # no file descriptor behind sys.stdout (a test's capture)
        pass


def main(argv: list[str] | None = None) -> int:
    from sim.ownership import GenerationInterrupted

    argv = _glue_coordinates(sys.argv[1:] if argv is None else list(argv))
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser([command] if command in COMMANDS else [])
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (its line is printed), --help or --version
        return int(exc.code or 0)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminated)
    if getattr(args, "threads", None) is not None:
        import torch

        torch.set_num_threads(args.threads)
    try:
        status = args.func(args)
        sys.stdout.flush()
        return status
    except (GenerationInterrupted, Interrupted) as exc:
        print(f"interrupted: {_one_line(exc)}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`| head`): nothing more to say
        _drop_stdout()
        return 141
    except Exception as exc:
        if not isinstance(exc, _known()):
            raise
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        if isinstance(exc, OSError):
            _drop_stdout()
        return 2
