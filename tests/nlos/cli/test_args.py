"""Flags derived from a configuration field's schema: the range, choices, unit, help and default
of the flag are the field's, and only the flags given reach the configuration."""

from __future__ import annotations

import argparse
import dataclasses

import pytest

from nlos.cli import build_parser
from nlos.cli.args import Parser, config_flag, config_values
from sim.schema import Schema, spec


@dataclasses.dataclass(frozen=True)
class Knobs(Schema):
    count: int = spec(3, min=1, max=9, doc="how many")
    scale: float = spec(1.0, gt=0.0, lt=5.0, unit="m", doc="how far")
    mode: str = spec("fast", choices=("fast", "slow"), doc="which way")
    picks: tuple[str, ...] = spec(("a",), items=("a", "b", "c"), doc="which ones")
    speeds: tuple[float, ...] = spec((1.0, 2.0), min=0.0, max=10.0, unit="km/h", doc="how fast")


def _parser() -> Parser:
    p = Parser(prog="knobs")
    for name in ("count", "scale", "mode", "picks", "speeds"):
        config_flag(p, Knobs, name)
    return p


def _error(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit):
        _parser().parse_args(argv)
    return capsys.readouterr().err


def test_the_flags_take_the_fields_ranges_choices_and_units(capsys):
    assert "expected an integer in [1, 9], got 10" in _error(["--count", "10"], capsys)
    assert "expected a finite number in (0.0, 5.0) m, got 5" in _error(["--scale", "5"], capsys)
    assert "expected a finite number in (0.0, 5.0) m, got 0" in _error(["--scale", "0"], capsys)
    assert "invalid choice: 'medium'" in _error(["--mode", "medium"], capsys)
    assert "invalid choice: 'd'" in _error(["--picks", "a", "d"], capsys)
    assert "expected a finite number in [0.0, 10.0] km/h, got 11" in _error(["--speeds", "1", "11"], capsys)


def test_only_the_given_flags_reach_the_configuration():
    args = _parser().parse_args(["--count", "9", "--picks", "b", "c", "--speeds", "0", "10"])
    given = config_values(args, Knobs)
    assert given == {"count": 9, "picks": ("b", "c"), "speeds": (0.0, 10.0)}
    assert dataclasses.replace(Knobs(), **given) == Knobs(count=9, picks=("b", "c"), speeds=(0.0, 10.0))
    assert config_values(_parser().parse_args([]), Knobs) == {}


def test_the_help_is_the_fields_doc_with_its_default():
    text = _parser().format_help()
    for fragment in ("how many (default 3)", "how far (default 1.0 m)", "which way (default fast)",
                     "which ones (default a)", "how fast (default 1.0 2.0 km/h)"):
        assert fragment in " ".join(text.split())


def _flag_dests(command: str) -> dict[str, str]:
    """Flag -> destination of the config-derived flags of one command of the real parser."""
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {a.option_strings[0]: a.dest for a in sub.choices[command]._actions if "." in a.dest}


@pytest.mark.parametrize(("command", "flags"), [
    ("sweep", {"--scenarios", "--min-nlos-frames", "--max-scenarios", "--grow-on", "--seed", "--workers", "--conflict"}),
    ("closedloop", {"--speeds", "--scenarios", "--policies", "--seed", "--conflicts", "--conflict-free"}),
    ("generate", {"--conflict", "--ego-speed"}),
    ("train", {"--init", "--freeze", "--init-lr-scale"}),
])
def test_the_commands_flags_that_mirror_a_configuration_field_come_from_its_schema(command, flags):
    assert set(_flag_dests(command)) == flags


def test_a_field_range_reaches_the_command_line(capsys):
    from nlos.sweep import SweepConfig

    biggest = {f.name: f for f in dataclasses.fields(SweepConfig)}["max_scenarios"].metadata["max"]
    base = ["sweep", "ego_speed", "--values", "0", "--run", "."]
    assert config_values(build_parser().parse_args(base + ["--max-scenarios", str(biggest)]), SweepConfig) == {
        "max_scenarios": biggest}
    with pytest.raises(SystemExit):
        build_parser().parse_args(base + ["--max-scenarios", str(biggest + 1)])
    assert f"expected an integer in [1, {biggest}]" in capsys.readouterr().err
