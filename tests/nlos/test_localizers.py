"""The localizer interface: every localizer reads only the inputs it names, and ``locate`` is the
model's classes and map fed to the tracer."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nlos.bev import BevConfig
from nlos.data import Batch, Sample
from nlos.localizers import FixedGeometry, FrameInputs, Park, Proposed, Scheiner, can_run, locate, predict
from nlos.tracer import trace, trace_with_walls
from nlos.baselines.scheiner import scheiner
from nlos.models import Outputs
from sim.labels import Label


class _Fixed(torch.nn.Module):
    """A stand-in classifier: every query point a given class, a given surface map."""

    def __init__(self, classes: np.ndarray, surface_logits: np.ndarray):
        super().__init__()
        self.classes, self.surface = torch.as_tensor(classes), torch.as_tensor(surface_logits, dtype=torch.float32)

    def forward(self, batch: Batch) -> Outputs:
        logits = torch.nn.functional.one_hot(self.classes, 6).float()
        return Outputs(logits[: len(batch.query)], self.surface[None])


def _frame() -> FrameInputs:
    rng = np.random.default_rng(0)
    xy = np.concatenate([rng.normal([6.0, 2.0], 0.2, (8, 2)), rng.normal([9.0, -4.0], 0.2, (8, 2))])
    walls = np.array([[4.0, -6.0, 12.0, -6.0]])
    return FrameInputs(xy, np.full(16, 1.2), np.array([0.0, 0.0]), walls=walls, normals=np.array([[0.0, 1.0]]))


def test_each_localizer_runs_only_on_the_inputs_it_names():
    frame = _frame()
    bev = BevConfig()
    assert not can_run(Proposed(bev), frame) and can_run(Scheiner(), frame) and not can_run(Park(), frame)
    assert not can_run(FixedGeometry(), frame)
    with pytest.raises(ValueError, match="Proposed needs the frame's classes, surface"):
        Proposed(bev)(frame)
    # Scheiner et al. through the interface is the function on the same arrays
    got, want = Scheiner()(frame), scheiner(frame.xy, frame.doppler, frame.radar_velocity, frame.walls, frame.normals)
    assert np.array_equal(got.position, want.position) and np.array_equal(got.source, want.source)


def test_locate_feeds_the_models_classes_and_map_to_the_tracer():
    frame = _frame()
    bev = BevConfig()
    classes = np.array([Label.FIRST] * 8 + [Label.THIRD] * 8)
    logits = np.where(np.arange(bev.shape[1])[None] % 7 == 0, 4.0, -4.0) * np.ones(bev.shape)
    model = _Fixed(classes, logits)
    sample = Sample(points=torch.zeros(16, 5), n_query=16, labels=torch.zeros(16, dtype=torch.long),
                    surface=torch.zeros(bev.shape), sequence=0, frame=0, ego="static")
    pred, surface = predict(model, sample)
    assert np.array_equal(pred, classes)
    np.testing.assert_allclose(surface, 1 / (1 + np.exp(-logits)), rtol=1e-6)
    done = locate(model, sample, frame, Proposed(bev))
    want = trace(frame.xy, classes, surface, bev, doppler=frame.doppler, radar_speed=0.0)
    assert np.array_equal(done.estimates.position, want.position) and done.learn_s >= 0 and done.trace_s >= 0
    assert np.array_equal(done.frame.classes, classes) and frame.classes is None  # the caller's frame is left as it was
    fixed = FixedGeometry()(done.frame)
    ref = trace_with_walls(frame.xy, classes, frame.walls, frame.normals, doppler=frame.doppler, radar_speed=0.0)
    assert np.array_equal(fixed.position, ref.position) and len(fixed) > 0
