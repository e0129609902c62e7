"""Photos of msc's own forward model (sample_images/pneunet_dynamic, pneunet_two_groups, pneunet_static)
against the 16-element coordinates they were drawn from (ground_truth.json "fine_mesh").

The body is a PneuNet (L = 112 mm, H = 15.3 mm, pleats sticking out 8 mm on its +x2 side, one gap of
2.8 mm between each two, 1.4 mm at either end), clamped horizontally at the left and sagging under
gravity at rest (tip 9.4 mm low), then bent by chamber pressure up to 90 degrees. The truth's world
frame is the image's (x right, y up, origin at the root), which is also the reconstruction's: x is the
rest body's tangent at the clamp, and the root leaves the clamp horizontally. Read as
``msc reconstruct <set> --length 0.112 --elements 16``. Measured, worst over nodes and frames:

| set | positions (% of L) | r_x (deg) | thickness (%) | H (mm) | down vs (0, -1) (deg) |
|---|---|---|---|---|---|
| pneunet_static (8 frames) | 0.14 | 0.40 | 1.47 | 15.43 | 0.004 |
| pneunet_dynamic (5) | 0.18 | 0.51 | 1.06 | 15.44 | 0.001 |
| pneunet_two_groups (5) | 0.20 | 0.82 | 1.58 | 15.47 | 0.010 |

(thickness: |r_y| H_read against |r_y,true| 0.0153 m at every node). Before: H 17.66 mm, |r_y| 0.87-0.99
along the body, the tip of the 90 degree frames 1.25 % of L and 4.2 degrees off, and x along the rest
chord, 4.8 degrees from the image rows.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from msc.pipeline.extract import ExtractOptions, extract_folder
from msc.pipeline.reconstruct import reconstruct

SAMPLES = Path(__file__).resolve().parents[1] / "sample_images"
SETS = ("pneunet_static", "pneunet_dynamic", "pneunet_two_groups")
ELEMENTS = 16
TRUE_HEIGHT_M = 0.0153

_CACHE: dict = {}


def _read(name):
    if name not in _CACHE:
        folder = SAMPLES / name
        fine = json.loads((folder / "ground_truth.json").read_text())["fine_mesh"]
        extraction = extract_folder(folder, ExtractOptions(length_m=fine["length_m"]))
        nodal = reconstruct(extraction.cloud, (ELEMENTS, extraction.length_m, extraction.height_m))
        truth = np.array([frame["nodes"] for frame in fine["frames"]])  # (frames, nodes, 6)
        _CACHE[name] = extraction, nodal, truth, fine["length_m"]
    return _CACHE[name]


def _angle_deg(a, b):
    return np.degrees(np.abs(np.arctan2(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0], np.sum(a * b, axis=-1))))


@pytest.mark.parametrize("name", SETS)
def test_rest_thickness_is_the_body_without_its_pleats(name):
    """H is read at the gap floors (the body's own face shows only between two pleats): within 2 % of
    15.3 mm (measured +0.8 to +1.1 %; 0.25 px of it is the renderer's, which draws every body 0.25 px
    thick). The envelope of the pleated side read the pleat tops over the last pitch at each end: 17.66 mm."""
    extraction, _, _, _ = _read(name)
    assert extraction.frames[0].pleated_side != 0
    assert extraction.height_m == pytest.approx(TRUE_HEIGHT_M, rel=0.02)


@pytest.mark.parametrize("name", SETS)
def test_nodes_against_the_simulation(name):
    """Every node of every frame, the 90 degree frames' tips included: positions within 0.3 % of L, r_x
    within 1 degree, and the thickness |r_y| H within 2 % of the truth's |r_y| 0.0153 m."""
    extraction, nodal, truth, length = _read(name)
    got = nodal.q.reshape(truth.shape)
    assert len(got) == len(truth)
    positions = np.linalg.norm(got[..., :2] - truth[..., :2], axis=-1) / length
    assert positions.max() < 0.003, positions.max(axis=1)
    directions = _angle_deg(got[..., 2:4], truth[..., 2:4])
    assert directions.max() < 1.0, directions.max(axis=1)
    thickness = (np.linalg.norm(got[..., 4:6], axis=-1) * extraction.height_m
                 / (np.linalg.norm(truth[..., 4:6], axis=-1) * TRUE_HEIGHT_M))
    assert np.abs(thickness - 1).max() < 0.02, np.abs(thickness - 1).max(axis=1)


@pytest.mark.parametrize("name", SETS)
def test_gravity_direction_and_the_world_frame(name):
    """Down in the shapes' frame is the truth's (0, -1) turned into the reconstruction's frame (the
    rotation that best maps the reconstructed rest nodes onto the truth's), within 0.25 degrees
    (measured 0.01); and that frame is the truth's: x along the root, not along the sagging chord."""
    extraction, nodal, truth, _ = _read(name)
    got = nodal.q[0].reshape(truth.shape[1:])[:, :2]
    ref = truth[0, :, :2]
    turn = np.arctan2(np.sum(got[:, 0] * ref[:, 1] - got[:, 1] * ref[:, 0]), np.sum(got * ref))
    assert abs(np.degrees(turn)) < 0.25  # the chord is 4.8 degrees off the root
    down = np.array([-np.sin(turn), -np.cos(turn)])  # R(-turn) (0, -1): the truth's down in our frame
    g = extraction.gravity_direction
    assert np.linalg.norm(g) == pytest.approx(1.0)
    assert _angle_deg(g, down) < 0.25


def test_shapes_file_records_down(tmp_path):
    """`msc reconstruct photos/ --length 0.112 --elements 16` writes the photos' down as a top-level
    "gravity_direction", and read_shapes returns it."""
    from typer.testing import CliRunner

    from msc.cli.main import app
    from msc.pipeline.shapes_io import read_shapes

    out = tmp_path / "shapes.json"
    result = CliRunner().invoke(app, ["reconstruct", str(SAMPLES / "pneunet_dynamic"), "--length", "0.112",
                                      "--elements", str(ELEMENTS), "--out", str(out), "--no-log"])
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert doc["mesh"]["n_elements"] == ELEMENTS
    g = np.array(doc["gravity_direction"])
    assert _angle_deg(g, np.array([0.0, -1.0])) < 0.25
    np.testing.assert_allclose(read_shapes(out).gravity_direction, g / np.linalg.norm(g))
