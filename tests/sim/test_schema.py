"""Tests of the validated TOML -> frozen dataclass loader (`sim.schema`).

The dataclasses below are small stand-ins written for these tests only; every expected message
fragment is spelled out by hand from the rules declared on them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import pytest

from sim.schema import ConfigError, FieldError, Schema, from_dict, load_toml, spec, to_dict

SRC = "cfg/test_scene.toml"


@dataclass(frozen=True)
class Wall(Schema):
    offset: float = spec(0.0, min=-2.0, max=20.0)
    count: int = spec(1, min=0, max=10)
    height: float | None = spec(None, gt=0.0, max=50.0)
    gaps: tuple[tuple[float, float], ...] = spec((), min=0.0)

    def _check(self) -> None:
        for i, (a, b) in enumerate(self.gaps):
            if not a < b:
                raise FieldError(f"gaps[{i}]", f"expected [from, to] with from < to, got [{a}, {b}]")


@dataclass(frozen=True)
class Layout(Schema):
    far_side: str = spec("wall", choices=("wall", "open"))
    width: float = spec(5.5, gt=0.0, lt=30.0)
    enabled: bool = True
    walls: dict[str, Wall] = spec(factory=dict)


@dataclass(frozen=True)
class Obj(Schema):
    name: str
    size: tuple[float, float, float] = spec((1.0, 1.0, 1.0), gt=0.0)
    samples: tuple[float, ...] = spec((0.0, 0.0, 0.0), length=3)
    tags: tuple[str, ...] = spec(("a",), min_length=1)


@dataclass(frozen=True)
class Root(Schema):
    name: str
    layout: Layout | None = None
    objects: tuple[Obj, ...] = ()
    margin: float = spec(5.0, min=0.0)


def build(data, source=SRC):
    return from_dict(Root, data, source=source)


def error_of(data, source=SRC) -> str:
    with pytest.raises(ConfigError) as info:
        build(data, source)
    return str(info.value)


def assert_names(msg: str, field: str, *allowed: str, source: str = SRC) -> None:
    assert source in msg, msg
    assert f"'{field}'" in msg, msg
    for a in allowed:
        assert a in msg, msg


# --- passing round trip ---------------------------------------------------------------------


def test_round_trip_ints_for_floats_defaults_and_to_dict():
    data = {
        "name": "demo",
        "layout": {"width": 6, "walls": {"frontal": {"offset": 1, "gaps": [[2, 3.5]], "height": 4}}},
        "objects": [{"name": "box", "size": [1, 2, 3]}],
    }
    root = build(data)
    assert root.name == "demo"
    # ints accepted for floats, and become floats
    assert root.layout.width == 6.0 and type(root.layout.width) is float
    w = root.layout.walls["frontal"]
    assert isinstance(w, Wall)
    assert w.offset == 1.0 and type(w.offset) is float
    assert w.height == 4.0 and type(w.height) is float
    assert w.gaps == ((2.0, 3.5),) and all(type(v) is float for g in w.gaps for v in g)
    assert root.objects[0].size == (1.0, 2.0, 3.0) and all(type(v) is float for v in root.objects[0].size)
    # defaults filled in
    assert w.count == 1
    assert root.layout.far_side == "wall" and root.layout.enabled is True
    assert root.objects[0].samples == (0.0, 0.0, 0.0) and root.objects[0].tags == ("a",)
    assert root.margin == 5.0
    # frozen
    with pytest.raises(dataclasses.FrozenInstanceError):
        root.name = "x"  # type: ignore[misc]

    plain = to_dict(root)
    assert plain == {
        "name": "demo",
        "layout": {
            "far_side": "wall",
            "width": 6.0,
            "enabled": True,
            "walls": {"frontal": {"offset": 1.0, "count": 1, "height": 4.0, "gaps": [[2.0, 3.5]]}},
        },
        "objects": [{"name": "box", "size": [1.0, 2.0, 3.0], "samples": [0.0, 0.0, 0.0], "tags": ["a"]}],
        "margin": 5.0,
    }

    def only_plain(v):
        if isinstance(v, dict):
            return all(isinstance(k, str) and only_plain(x) for k, x in v.items())
        if isinstance(v, list):
            return all(only_plain(x) for x in v)
        return v is None or isinstance(v, str | int | float | bool)

    assert only_plain(plain)
    # and the plain form loads back to an equal object
    assert build(plain) == root


def test_optional_field_takes_none_and_minimal_input():
    root = build({"name": "n", "layout": None})
    assert root.layout is None and root.objects == () and root.margin == 5.0
    assert build({"name": "n", "layout": {"walls": {"w": {}}}}).layout.walls["w"].height is None


# --- unknown keys ---------------------------------------------------------------------------


def test_unknown_top_level_key_lists_allowed_fields():
    msg = error_of({"name": "n", "colour": "red"})
    assert_names(msg, "colour", "layout", "margin", "name", "objects")
    assert "unknown" in msg


def test_unknown_nested_key_in_dict_of_dataclasses():
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"ofset": 1.0}}}})
    assert_names(msg, "layout.walls.frontal.ofset", "count", "gaps", "height", "offset")


def test_unknown_key_inside_array_of_tables():
    msg = error_of({"name": "n", "objects": [{"name": "a"}, {"name": "b", "colour": 1}]})
    assert_names(msg, "objects[1].colour", "name", "samples", "size", "tags")


# --- wrong types ----------------------------------------------------------------------------


def test_string_where_number_expected():
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"offset": "far"}}}})
    assert_names(msg, "layout.walls.frontal.offset", "number", "'far'")


def test_bool_where_number_expected():
    msg = error_of({"name": "n", "margin": True})
    assert_names(msg, "margin", "number")


def test_bool_where_int_expected():
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"count": True}}}})
    assert_names(msg, "layout.walls.frontal.count", "integer")


def test_float_where_int_expected():
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"count": 2.5}}}})
    assert_names(msg, "layout.walls.frontal.count", "integer", "2.5")
    # even an integral float is not an integer
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"count": 2.0}}}})
    assert_names(msg, "layout.walls.frontal.count", "integer")


def test_number_where_string_or_bool_expected():
    assert_names(error_of({"name": 3}), "name", "string")
    assert_names(error_of({"name": "n", "layout": {"enabled": 1}}), "layout.enabled", "true or false")


def test_scalar_where_table_or_array_expected():
    assert_names(error_of({"name": "n", "layout": {"walls": {"frontal": 3}}}), "layout.walls.frontal", "table")
    assert_names(error_of({"name": "n", "layout": {"walls": 3}}), "layout.walls", "table")
    assert_names(error_of({"name": "n", "objects": {"name": "a"}}), "objects", "array")


def test_wrong_type_inside_optional_field():
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"height": "tall"}}}})
    assert_names(msg, "layout.walls.frontal.height", "number")


def test_wrong_type_in_tuple_element():
    msg = error_of({"name": "n", "objects": [{"name": "a"}, {"name": "b", "size": [1.0, 2.0, "x"]}]})
    assert_names(msg, "objects[1].size[2]", "number")


def test_non_finite_number_rejected():
    msg = error_of({"name": "n", "margin": float("nan")})
    assert_names(msg, "margin", "finite")
    msg = error_of({"name": "n", "margin": float("inf")})
    assert_names(msg, "margin", "finite")


# --- out of range ---------------------------------------------------------------------------


def test_out_of_range_min_max_names_range():
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"offset": -3.0}}}})
    assert_names(msg, "layout.walls.frontal.offset", ">= -2.0", "[-2.0, 20.0]", "-3.0")
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"offset": 25}}}})
    assert_names(msg, "layout.walls.frontal.offset", "<= 20.0", "[-2.0, 20.0]")


def test_bounds_are_inclusive_for_min_max():
    w = build({"name": "n", "layout": {"walls": {"a": {"offset": -2, "count": 10}, "b": {"offset": 20, "count": 0}}}})
    assert w.layout.walls["a"].offset == -2.0 and w.layout.walls["b"].offset == 20.0


def test_out_of_range_exclusive_bounds():
    msg = error_of({"name": "n", "layout": {"width": 0.0}})
    assert_names(msg, "layout.width", "> 0.0", "(0.0, 30.0)")
    msg = error_of({"name": "n", "layout": {"width": 30}})
    assert_names(msg, "layout.width", "< 30", "(0.0, 30.0)")


def test_out_of_range_int():
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"count": 11}}}})
    assert_names(msg, "layout.walls.frontal.count", "<= 10", "[0, 10]")


def test_out_of_range_optional_field():
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"height": 0}}}})
    assert_names(msg, "layout.walls.frontal.height", "> 0.0", "(0.0, 50.0]")


def test_out_of_range_tuple_element_names_index():
    msg = error_of({"name": "n", "objects": [{"name": "a"}, {"name": "b", "size": [1.0, 2.0, 0.0]}]})
    assert_names(msg, "objects[1].size[2]", "> 0.0", "(0.0, inf)")


def test_out_of_range_in_tuple_of_tuples_names_index():
    # ``gaps`` declares min=0.0; a negative distance inside a [from, to] pair must be refused.
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"gaps": [[1.0, 2.0], [-1.0, 3.0]]}}}})
    assert_names(msg, "layout.walls.frontal.gaps[1][0]", ">= 0.0")


# --- choices --------------------------------------------------------------------------------


def test_bad_choice_lists_choices():
    msg = error_of({"name": "n", "layout": {"far_side": "sideways"}})
    assert_names(msg, "layout.far_side", "'wall'", "'open'", "'sideways'")


# --- required / lengths ---------------------------------------------------------------------


def test_missing_required_field():
    msg = error_of({"layout": {}})
    assert_names(msg, "name", "missing")
    msg = error_of({"name": "n", "objects": [{"name": "a"}, {"size": [1, 1, 1]}]})
    assert_names(msg, "objects[1].name", "missing")


def test_wrong_fixed_tuple_length():
    msg = error_of({"name": "n", "objects": [{"name": "a", "size": [1.0, 2.0]}]})
    assert_names(msg, "objects[0].size", "3 values", "got 2")


def test_wrong_inner_tuple_length():
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"gaps": [[1.0, 2.0, 3.0]]}}}})
    assert_names(msg, "layout.walls.frontal.gaps[0]", "2 values", "got 3")


def test_length_rule_on_variable_tuple():
    msg = error_of({"name": "n", "objects": [{"name": "a", "samples": [1.0, 2.0]}]})
    assert_names(msg, "objects[0].samples", "3 values", "got 2")


def test_min_length_rule():
    msg = error_of({"name": "n", "objects": [{"name": "a", "tags": []}]})
    assert_names(msg, "objects[0].tags", "at least 1")


# --- cross-field hook ---------------------------------------------------------------------------


def test_check_hook_field_error_becomes_config_error_with_path():
    msg = error_of({"name": "n", "layout": {"walls": {"frontal": {"gaps": [[1.0, 2.0], [5.0, 5.0]]}}}})
    assert_names(msg, "layout.walls.frontal.gaps[1]", "from < to", "[5.0, 5.0]")


# --- construction in code -------------------------------------------------------------------------


def test_rules_run_when_built_in_code():
    with pytest.raises(FieldError) as info:
        Wall(offset=25.0)
    assert str(info.value) == "Wall: field 'offset': expected a value <= 20.0, got 25.0 (allowed range [-2.0, 20.0])"


def test_rules_reach_nested_tuples_in_code():
    with pytest.raises(FieldError) as info:
        Obj(name="a", size=(1.0, -1.0, 1.0))
    assert info.value.field == "size[1]" and "> 0.0" in str(info.value)


def test_check_hook_runs_in_code_and_on_replace():
    ok = Wall(gaps=((1.0, 2.0),))
    with pytest.raises(FieldError) as info:
        dataclasses.replace(ok, gaps=((3.0, 2.0),))
    assert "Wall: field 'gaps[0]'" in str(info.value)


def test_nan_breaks_a_bounded_rule():
    with pytest.raises(FieldError) as info:
        Wall(offset=float("nan"))
    assert "got nan" in str(info.value)


def test_choices_checked_in_code():
    with pytest.raises(FieldError):
        Layout(far_side="closed")


def test_from_dict_refuses_a_dataclass_that_skips_the_rules():
    @dataclass(frozen=True)
    class Plain:
        x: float = spec(1.0, min=0.0)

    with pytest.raises(TypeError):
        from_dict(Plain, {"x": -1.0}, source=SRC)


def test_config_error_is_value_error():
    assert issubclass(ConfigError, ValueError)


# --- files ----------------------------------------------------------------------------------


def test_load_toml_then_from_dict(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(
        'name = "demo"\n'
        "[layout]\nwidth = 7\n"
        "[layout.walls.frontal]\noffset = 1\ngaps = [[0, 2.5]]\n"
        '[[objects]]\nname = "a"\n'
        '[[objects]]\nname = "b"\nsize = [2, 3, 4]\n'
    )
    data = load_toml(path)
    root = from_dict(Root, data, source=str(path))
    assert root.layout.width == 7.0
    assert root.layout.walls["frontal"].gaps == ((0.0, 2.5),)
    assert [o.name for o in root.objects] == ["a", "b"]
    assert root.objects[1].size == (2.0, 3.0, 4.0)


def test_error_from_toml_file_names_file_and_path(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "demo"\n[[objects]]\nname = "a"\n[[objects]]\nname = "b"\nsize = [1, 1, -2]\n')
    with pytest.raises(ConfigError) as info:
        from_dict(Root, load_toml(path), source=str(path))
    assert_names(str(info.value), "objects[1].size[2]", "> 0.0", source=str(path))


def test_invalid_toml_syntax_names_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "demo"\n[layout\nwidth = 3\n')
    with pytest.raises(ConfigError) as info:
        load_toml(path)
    msg = str(info.value)
    assert str(path) in msg
    assert "TOML" in msg


def test_missing_file_names_path(tmp_path):
    path = tmp_path / "nope" / "missing.toml"
    with pytest.raises(ConfigError) as info:
        load_toml(path)
    msg = str(info.value)
    assert str(path) in msg
    assert "not found" in msg


def test_load_toml_accepts_str_path(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("a = 1\n[b]\nc = [1, 2]\n")
    assert load_toml(str(path)) == {"a": 1, "b": {"c": [1, 2]}}
