"""The simulated camera renders only the pixels the line extractor reads: those pixels as the
whole frame has them, and the extractor's points the same as from the whole frame, while it
tracks a mirror that moved (its rays move too)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.camera import FrameSource
from drivers.sim.camera import SimulatedCamera
from localization.camera import CameraModel
from localization.field import Field
from localization.lines import LineExtractor


@pytest.fixture(scope="module")
def field() -> Field:
    return Field()


def poses(count: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield float(rng.uniform(-4.0, 4.0)), float(rng.uniform(-2.5, 2.5)), float(rng.uniform(-math.pi, math.pi))


def test_a_region_holds_exactly_what_the_whole_frame_holds_there(field):
    model = CameraModel()
    read = LineExtractor(model).pixels_read()
    whole, region = SimulatedCamera(field, model, seed=3), SimulatedCamera(field, model, seed=3)
    for k, pose in enumerate(poses(12)):
        others = [(pose[0] + 0.6, pose[1] - 0.2)] if k % 3 == 0 else []
        brightness = 0.7 if k % 2 else 1.0
        full = whole.render(pose, others, brightness)
        part = region.render(pose, others, brightness, pixels=read)
        assert part.shape == full.shape and part.dtype == full.dtype
        assert np.array_equal(part.reshape(-1, 3)[read], full.reshape(-1, 3)[read]), pose
        # Not the whole frame drawn: most of it is left black.
        assert np.count_nonzero(part.reshape(-1, 3).any(axis=1)) < 0.5 * full.shape[0] * full.shape[1]


def test_a_region_on_the_frame_edges_has_the_blur_border_of_the_whole_frame(field):
    # Beyond the mirror the frame is black plus image noise, so the blur at the frame's edges
    # depends on which pixel stands in for the one past the edge (OpenCV reflects about the edge
    # pixel). Every edge pixel, the four corners, and a few inside the mirror ring.
    model = CameraModel()
    height, width = model.image_size
    edges = np.concatenate(
        [np.arange(width), (height - 1) * width + np.arange(width), np.arange(height) * width,
         np.arange(height) * width + width - 1, [(height // 2) * width + width // 2 + 100]]
    )  # fmt: skip
    whole, region = SimulatedCamera(field, model, seed=5), SimulatedCamera(field, model, seed=5)
    for pose in poses(4, seed=2):
        full = whole.render(pose)
        part = region.render(pose, pixels=edges)
        assert np.array_equal(part.reshape(-1, 3)[edges], full.reshape(-1, 3)[edges]), pose


def test_the_extractor_reads_only_the_pixels_it_names_while_it_tracks_a_moved_mirror(field):
    # The mirror 6 px off where the model says: the extractor re-centres its rays (every tenth
    # frame), and each frame it reads must be among the pixels it named before that frame. The
    # pixels it did not name are made white in one copy: its points must not change.
    true_model = CameraModel().with_changes((6.0, -4.0))
    camera = SimulatedCamera(field, true_model, seed=7)
    whole, named = LineExtractor(CameraModel()), LineExtractor(CameraModel())
    centres = {named.center}
    for pose in poses(25, seed=1):
        frame = camera.render(pose)
        read = named.pixels_read()
        spoiled = np.full_like(frame, 255)
        spoiled.reshape(-1, 3)[read] = frame.reshape(-1, 3)[read]
        expected, got = whole.extract(frame), named.extract(spoiled)
        assert np.array_equal(expected, got), pose
        centres.add(named.center)
    assert len(centres) > 1, "the rays never moved: the test did not exercise re-centring"
    assert named.center == pytest.approx(true_model.center_px, abs=1.0)


def test_a_frame_source_offers_the_pixels_its_processing_reads():
    read = np.arange(10)
    source = FrameSource(lambda: None)
    assert source.pixels_read() is None  # nothing processes its frames: a whole frame
    source.process_with(lambda frame, stamp: frame, reads=lambda: read)
    assert source.pixels_read() is read
    plain = FrameSource(lambda: None)
    plain.process_with(lambda frame, stamp: frame)
    assert plain.pixels_read() is None


def test_the_blur_loop_refuses_indices_outside_its_buffers():
    from drivers.sim import _camera_kernels

    drawn, frame = np.zeros((10, 3), np.uint8), np.zeros((4, 3), np.uint8)
    with pytest.raises(ValueError, match="neighbour index"):
        _camera_kernels.blur_at(drawn, np.full((1, 9), 10, np.int32), np.array([0]), frame)
    with pytest.raises(ValueError, match="pixel index"):
        _camera_kernels.blur_at(drawn, np.zeros((1, 9), np.int32), np.array([4]), frame)
    with pytest.raises(ValueError, match="neighbours"):
        _camera_kernels.blur_at(drawn, np.zeros((2, 9), np.int32), np.array([0]), frame)
