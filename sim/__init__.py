"""Synthetic multipath radar simulator for NLOS pedestrian scenes (T-junction testbeds).

The chain: a scene file -> :func:`load_scene` (meshes + planar reflectors) -> a scenario
(:func:`sample_scenario`, or :func:`demo_scenario`) -> :class:`Simulator` (Embree-checked
image-source :class:`Tracer`, FMCW radar model) -> labelled radar frames; ``sim.generate.generate`` writes
whole datasets (:func:`read_scenario` reads a file back). Units SI, world frame the scene's own.

Example::

    import numpy as np
    import sim

    scene = sim.load_scene(sim.builtin_scene("b1.toml"))
    paths = sim.Tracer(scene).specular_paths(np.array([-8.0, -1.0, 0.6]), np.array([[3.0, 8.0, 0.6]]), 2)
    print(paths.length)                    # one-way path lengths (m), direct and via the walls

    scenario = sim.demo_scenario(scene.spec, np.random.default_rng(0), ego_speed_kmh=10.0)
    frame = sim.Simulator(scenario, sim.SimulationConfig(), seed=0).frame(3.0, np.random.default_rng(1))
    det = frame.detections                 # radar points (x, y, doppler, rcs, snr), labels, provenance
    print(len(det), np.bincount(det.label, minlength=len(sim.LABEL_NAMES)))

Names are imported on first use, so ``import sim`` itself stays light. (A function named like its
module, ``generate``, is not re-exported: ``import sim.generate`` would shadow it.)
"""

from __future__ import annotations

import importlib.util
import sys

from .lazy import lazy_exports

__version__ = "0.1.0"

#: Public names and the module that defines each.
_EXPORTS = {
    "load_scene": "sim.meshing", "build_scene": "sim.meshing", "builtin_scene": "sim.scene", "load_scenes": "sim.meshing",
    "SceneSpec": "sim.scene", "Scene": "sim.scene",
    "Tracer": "sim.raytrace", "Returns": "sim.raytrace",
    "RadarConfig": "sim.radar", "Detections": "sim.detection",
    "Simulator": "sim.simulator", "SimulationConfig": "sim.simulator", "RadarFrame": "sim.simulator",
    "ScenarioSpec": "sim.scenario", "SamplerConfig": "sim.sampler", "sample_scenario": "sim.sampler",
    "demo_scenario": "sim.sampler", "split_plan": "sim.plan",
    "Camera": "sim.camera", "CameraConfig": "sim.camera", "Lidar": "sim.lidar", "LidarConfig": "sim.lidar",
    "GenerationConfig": "sim.generate",
    "read_scenario": "sim.dataset", "read_manifest": "sim.dataset", "DatasetError": "sim.dataset",
    "realism_report": "sim.stats", "ConfigError": "sim.schema",
    "Label": "sim.labels", "LABEL_NAMES": "sim.labels", "Semantic": "sim.labels",
    "RadarEnv": "sim.env", "EnvConfig": "sim.env",
}
__all__ = ["__version__", *_EXPORTS]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)


def _register_env() -> None:
    """Register ``nlos_radar/TJunction-v0`` (:mod:`sim.env`) with gymnasium. The environment's
    module is named, not imported: only gymnasium's registry is loaded here."""
    from gymnasium.envs.registration import register, registry

    if "nlos_radar/TJunction-v0" not in registry:  # a reload of the package registers once
        register(id="nlos_radar/TJunction-v0", entry_point="sim.env:RadarEnv")


class _ThenRegister:
    """gymnasium's own loader, followed by the registration."""

    def __init__(self, inner):
        self._inner = inner

    def create_module(self, spec):
        return self._inner.create_module(spec)

    def exec_module(self, module) -> None:
        self._inner.exec_module(module)
        _register_env()

    def __getattr__(self, name: str):  # resource readers and the like: the real loader's
        return getattr(self._inner, name)


class _OnGymnasiumImport:
    """Registers the environment the moment gymnasium is first imported, so that ``import sim``
    does not pay for gymnasium (about 0.2 s) in commands that never make an environment. (Plain
    classes: the finder and loader protocols need no base class, and importlib.abc is slow to import.)"""

    def find_spec(self, name, path, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            spec.loader = _ThenRegister(spec.loader)
        return spec


if "gymnasium" in sys.modules:
    _register_env()
elif not any(isinstance(f, _OnGymnasiumImport) for f in sys.meta_path):
    sys.meta_path.insert(0, _OnGymnasiumImport())
