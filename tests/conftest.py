"""Shared fixtures: the built-in scenes and their tracers (built once per session), and the
property tests' profile."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# The suite draws the same examples on every run, so CI is reproducible; HYPOTHESIS_PROFILE=explore
# draws new ones on each run, and what it finds becomes an explicit @example.
settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

from sim.raytrace import Tracer
from sim.meshing import load_scene

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "scenes"
FIXTURES = ROOT / "tests" / "fixtures"


@pytest.fixture(scope="session")
def b1():
    return load_scene(SCENES / "b1.toml")


@pytest.fixture(scope="session")
def b2():
    return load_scene(SCENES / "b2.toml")


@pytest.fixture(scope="session")
def tracer_b1(b1):
    return Tracer(b1)


@pytest.fixture(scope="session")
def tracer_b2(b2):
    return Tracer(b2)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory, b1, b2):
    """Four short scenarios (train and held-out, static and dynamic) with a small camera."""
    import dataclasses

    from sim.camera import CameraConfig
    from sim.generate import GenerationConfig, generate
    from sim.plan import split_plan
    from sim.sampler import SamplerConfig

    out = tmp_path_factory.mktemp("tiny_dataset")
    cfg = dataclasses.replace(GenerationConfig(), sampler=SamplerConfig(duration=1.0), camera=CameraConfig(width=64, height=32))
    generate(out, {"B1": b1.spec, "B2": b2.spec}, split_plan(4), cfg, seed=3, workers=1)
    return out


@pytest.fixture(scope="session")
def docstring_example():
    """The indented code block after ``Example::`` in a module's docstring, dedented."""

    def example(module) -> str:
        lines = module.__doc__.split("Example::", 1)[1].splitlines()[1:]
        block = []
        for line in lines:
            if line.strip() and not line.startswith("    "):
                break
            block.append(line[4:])
        return "\n".join(block)

    return example


@pytest.fixture(scope="session")
def tiny_train_toml() -> str:
    """A training configuration (TOML text) that trains in seconds; ``[model]`` is its last table."""
    return """
epochs = 1
batch_size = 4
[data]
history = 2
[data.bev]
resolution = 1.0
[model]
channels = 8
point_hidden = 16
image_channels = 8
depth_bins = 8
heads = 2
attention_layers = 1
"""
