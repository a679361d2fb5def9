"""Fuzzed scene files and manifests (hypothesis): each ends in a clean refusal naming the file,
or in a valid result; never in another exception, a hang or an unbounded allocation."""

from __future__ import annotations

import json
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim.dataset import DatasetError, read_manifest
from sim.meshing import load_scene
from sim.schema import ConfigError

#: Numbers a hostile file may hold: ordinary ones, huge, tiny, negative, NaN and infinities.
NUMBERS = st.one_of(st.floats(-50.0, 50.0), st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([0.0, -0.0, 1e-300, -1e300, 1e300, 1e308]))


def _toml(value) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    return json.dumps(value)


WALLS = st.lists(st.fixed_dictionaries({
    "start": st.tuples(NUMBERS, NUMBERS), "end": st.tuples(NUMBERS, NUMBERS),
    "thickness": NUMBERS, "height": NUMBERS,
    "gaps": st.lists(st.tuples(NUMBERS, NUMBERS), max_size=3),
}), max_size=3)
OBJECTS = st.lists(st.fixed_dictionaries({
    "position": st.tuples(NUMBERS, NUMBERS, NUMBERS), "size": st.tuples(NUMBERS, NUMBERS, NUMBERS), "yaw_deg": NUMBERS,
}), max_size=2)


def _scene_text(walls, objects, road_width) -> str:
    lines = ['name = "fuzz"', "[layout]", f"road_width = {_toml(road_width)}"]
    for i, w in enumerate(walls):
        lines += ["[[walls]]", f'name = "w{i}"', f"start = [{', '.join(map(_toml, w['start']))}]",
                  f"end = [{', '.join(map(_toml, w['end']))}]", f"thickness = {_toml(w['thickness'])}",
                  f"height = {_toml(w['height'])}",
                  "gaps = [" + ", ".join(f"[{_toml(a)}, {_toml(b)}]" for a, b in w["gaps"]) + "]"]
    for i, o in enumerate(objects):
        lines += ["[[objects]]", f'name = "o{i}"', f"position = [{', '.join(map(_toml, o['position']))}]",
                  f"size = [{', '.join(map(_toml, o['size']))}]", f"yaw_deg = {_toml(o['yaw_deg'])}"]
    return "\n".join(lines) + "\n"


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(walls=WALLS, objects=OBJECTS, road_width=NUMBERS)
def test_a_fuzzed_scene_file_is_refused_cleanly_or_builds_a_finite_scene(tmp_path, walls, objects, road_width):
    path = tmp_path / "fuzz.toml"
    path.write_text(_scene_text(walls, objects, road_width))
    try:
        scene = load_scene(path)
    except ConfigError as exc:
        assert str(path) in str(exc)
        return
    assert np.isfinite(scene.vertices).all() and np.isfinite(scene.bounds).all()
    assert np.isfinite(scene.reflectors.segments).all() and len(scene.faces) > 0


JSON_VALUES = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-3, 10**6), st.floats(allow_nan=False),
                                     st.text(max_size=30)),
                           lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
                           max_leaves=12)
ENTRIES = st.lists(st.one_of(JSON_VALUES, st.fixed_dictionaries({
    "file": st.one_of(st.sampled_from(["scenario_00000.npz", "../x/scenario_00000.npz", "/etc/passwd", ""]), st.text(max_size=20)),
    "index": st.one_of(st.integers(-2, 3), st.text(max_size=3), st.none()),
    "split": st.one_of(st.sampled_from(["train", "val"]), st.integers(), st.none()),
    "frames": st.one_of(st.integers(-1, 200), st.floats(allow_nan=False), st.none()),
    "points": st.one_of(st.integers(-1, 10**5), st.text(max_size=3)),
})), max_size=4)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(entries=ENTRIES, extra=st.dictionaries(st.sampled_from(["complete", "total", "version", "schema"]), JSON_VALUES,
                                              max_size=2))
def test_a_fuzzed_manifest_is_refused_cleanly_or_lists_only_files_of_its_dataset(tmp_path, entries, extra):
    body = {"schema": "nlos-radar-dataset", "version": 2, "complete": True, "scenarios": entries, **extra}
    (tmp_path / "manifest.json").write_text(json.dumps(body))
    try:
        manifest = read_manifest(tmp_path)
    except DatasetError as exc:
        assert str(tmp_path / "manifest.json") in str(exc)
        return
    for e in manifest["scenarios"]:
        assert (tmp_path / e["file"]).parent == tmp_path and e["file"] == f"scenario_{e['index']:05d}.npz"
