"""Extraction must not depend on a lucky resolution: the same scene photographed with more pixels gives
the same shape.

pneunet_two_lines rendered at 2x (1280x960, 7000 px/m) stopped with "two separate bodies found": on the
rest photo the clamp detection (a clamp of the body's colour widens the mask) measured the body's width
over a fixed 5 skeleton samples (10 px), which at 2x lay on one gap floor between two pleats (18 px
long); the next pleat, 1.52 times as wide, passed for a clamp block and the body was cut there, its
free part a second body once it bent. The reference width now spans a body thickness of skeleton and
reads the pleats' width (``ClampParams.reference_thicknesses``).
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from msc.pipeline.extract import ExtractOptions, clamp, extract_folder
from msc.pipeline.reconstruct import reconstruct

SAMPLES = Path(__file__).resolve().parents[1] / "sample_images"


def _render_module():
    spec = importlib.util.spec_from_file_location("msc_render_resolution", SAMPLES / "render.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _pleated_mask(scale: int, with_clamp: bool) -> np.ndarray:
    """A PneuNet-like mask at `scale` x its 1x size: a 28 px base layer with 8 pleats sticking out 14 px on
    one side (1.5 times the base), 40 px long with 9 px gaps, from x = 60; optionally a clamp block of the
    body's colour (3 base thicknesses tall) and its mount bar at the left end."""
    s = scale
    mask = np.zeros((240 * s, 560 * s), np.uint8)
    mask[100 * s:128 * s, 60 * s:500 * s] = 255
    for k in range(8):
        x0 = 62 * s + k * 49 * s
        mask[86 * s:100 * s, x0:x0 + 40 * s] = 255
    if with_clamp:
        mask[70 * s:160 * s, 30 * s:60 * s] = 255
        mask[105 * s:120 * s, 0:30 * s] = 255
    return mask


@pytest.mark.parametrize("scale", [1, 2, 3, 4])
def test_pleats_are_no_clamp_at_any_resolution(scale):
    """The pleats (1.5 times the base layer, longer than half a thickness) never pass for a clamp of the
    body's colour, whatever the pixel size; a clamp block is found at its face at every size."""
    assert clamp.detect(_pleated_mask(scale, with_clamp=False)) is None
    line = clamp.detect(_pleated_mask(scale, with_clamp=True))
    assert line is not None and line.detected
    assert np.abs(line.points[:, 0] - (60 * scale - 0.5)).max() < 1.5


def test_pneunet_at_twice_the_resolution_reconstructs(tmp_path):
    """Three photos of pneunet_two_lines (rest, the photo that stopped the run, the largest bend) drawn
    again from its 16-element truth at 2x (1280x960, 7000 px/m): every node within 0.3 % of L, as at 1x."""
    render = _render_module()
    fine = json.loads((SAMPLES / "pneunet_two_lines" / "ground_truth.json").read_text())["fine_mesh"]
    mesh = render.Mesh.straight(fine["n_elements"], fine["length_m"], fine["height_m"], fine["width_m"])
    (w, h), px_per_m, (u0, v0) = render.PRESSURE_CAMERA
    cam = render.Camera((2 * w, 2 * h), 2 * px_per_m, (2 * u0, 2 * v0))
    clamp_shapes = render.clamp_shapes(0.013, 0.012, -0.04)
    rng = np.random.default_rng(20256)
    picked = [0, 2, 6]
    truth = np.array([fine["frames"][k]["nodes"] for k in picked])
    for i, q in enumerate(truth):
        img = render.photo(cam, render.pneunet_polygons(mesh, q.ravel()), clamp_shapes, render.PNEUNET_BGR, rng,
                           shadow_px=(5, 6))
        render.write_atomic(tmp_path / f"frame_{i:03d}.png", render.cv2.imencode(".png", img)[1].tobytes())
    extraction = extract_folder(tmp_path, ExtractOptions(length_m=fine["length_m"]))
    assert extraction.clamp_line_px is None  # the dark clamp does not segment: no clamp of the body's colour
    nodal = reconstruct(extraction.cloud, (fine["n_elements"], extraction.length_m, extraction.height_m))
    got = nodal.q.reshape(truth.shape)
    positions = np.linalg.norm(got[..., :2] - truth[..., :2], axis=-1) / fine["length_m"]
    assert positions.max() < 0.003, positions.max(axis=1)
