"""Photos -> point clouds -> ANCF nodal coordinates, against the ground truth the images were drawn from.

The sample images (sample_images/render.py) are drawn from the ANCF field of known nodal coordinates:
the paper's quarter-circle motion (Eq. 33, Tables 1-2) and a PneuNet-sized bend. References are those
coordinates (independent of the extraction); the reconstruction is pipeline.reconstruct.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from msc.pipeline.extract import ExtractionError, ExtractOptions, extract_folder, read_image, write_image, write_overlays
from msc.pipeline.reconstruct import reconstruct

SAMPLES = Path(__file__).resolve().parents[1] / "sample_images"


def _angle_deg(a, b):
    return np.degrees(np.abs(np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.einsum("ij,ij->i", a, b))))


def _run(name):
    folder = SAMPLES / name
    camera = json.loads((folder / "camera.json").read_text())
    truth = json.loads((folder / "ground_truth.json").read_text())
    extraction = extract_folder(folder, ExtractOptions(scale_px_per_m=camera["px_per_m"]))
    mesh = truth["mesh"]
    nodal = reconstruct(extraction.cloud, (mesh["n_elements"], extraction.length_m, extraction.height_m))
    return extraction, nodal, truth


_CACHE: dict = {}


def _cached(name):
    if name not in _CACHE:
        _CACHE[name] = _run(name)
    return _CACHE[name]


def _trajectory_tangent(time_s, n_nodes, length_m=0.5, radius_m=0.25, period_s=0.010):
    """Unit tangent of the Eq. 33 position field (1 - s) (x1, 0) + s R (sin th, cos th - 1), th = pi x1 / 2L."""
    theta = np.linspace(0.0, np.pi / 2, n_nodes)
    s = (time_s / period_s) ** 2
    d = np.stack([(1 - s) + s * radius_m * np.pi / (2 * length_m) * np.cos(theta),
                  -s * radius_m * np.pi / (2 * length_m) * np.sin(theta)], 1)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.mark.parametrize("name", ["quarter_circle", "quarter_circle_jpeg"])
@pytest.mark.parametrize("frame", range(6))
def test_quarter_circle_from_photos(name, frame):
    """Photos of the paper's quarter-circle motion (Eq. 33, Tables 1-2, 8 elements, clamp in view).

    Node positions within 0.5% of L and |r_y| within 2% of the paper's nodal coordinates, every frame.
    Gradient directions: against the paper's r_x, r_y at t = 0 and 10 ms. In between, the paper's nodal
    r_x is not the tangent of the curve through its own nodal positions (Eq. 33 moves positions and
    gradients with the same (t/T)^2 weight, but the final arc is only 0.785 L long): the two differ by
    0.5, 2.3, 5.6, 6.3 degrees at node 9 for t = 2, 4, 6, 8 ms, which a photo shows only as a sub-pixel
    S-bend inside each element. There the reference is the analytic tangent of the Eq. 33 position
    field, with r_y normal to it (a photo shows no shear); it is itself approximate by that S-bend.
    Every node, the end nodes included, within 1 degree at t = 0, 2, 4, 10 ms (measured up to 0.71, node 9
    at t = 10 ms, JPEG, where the reference is exact); within 2.2 degrees at t = 6, 8 ms (measured up to
    1.22, node 9, t = 6 ms, PNG; it was 2.1 before the growth re-centred on the local half level). The
    free end keeps the line's own direction: its drawn face is square to the paper's r_x, not to this
    reference (docs/extract.md, centreline step 6). The end nodes need the points weighted by the
    material area they stand for (a bent body's inner side is sampled densely): unweighted they were 0.8-1.2
    degrees off at t = 10 ms.
    """
    extraction, nodal, truth = _cached(name)
    L = truth["mesh"]["length_m"]
    assert extraction.length_m == pytest.approx(L, rel=0.005)
    assert extraction.height_m == pytest.approx(truth["mesh"]["height_m"], rel=0.01)
    ref = np.array(truth["frames"][frame]["nodes"])
    time_s = truth["frames"][frame]["time_s"]
    got = nodal.q[frame].reshape(-1, 6)
    position_error = np.linalg.norm(got[:, :2] - ref[:, :2], axis=1).max() / L
    assert position_error < 0.005, f"node positions off by {position_error:.3%} of L"
    ry_ratio = np.linalg.norm(got[:, 4:6], axis=1) / np.linalg.norm(ref[:, 4:6], axis=1)
    assert np.abs(ry_ratio - 1).max() < 0.01  # measured up to 0.77% (t = 8 ms)
    if time_s in (0.0, 0.01):
        r_x, r_y = ref[:, 2:4], ref[:, 4:6]
    else:
        r_x = _trajectory_tangent(time_s, len(ref))
        r_y = np.stack([-r_x[:, 1], r_x[:, 0]], 1)
    errors = np.maximum(_angle_deg(got[:, 2:4], r_x), _angle_deg(got[:, 4:6], r_y))
    assert errors.max() < (2.2 if time_s in (0.006, 0.008) else 1.0), errors


def test_tapered_beam_gradients_describe_the_taper():
    """Fig. 13/14: the taper 0.2 -> 0.1 m is read as |r_y| = h(x1)/H (rest) and kept while bending (Eq. 34).

    JPEG only. |r_y| within 1.5% (measured up to 1.42%, t = 6 ms; the thickness comes from edge crossings
    at the local half level of a colour-linear feature, so the body's shadow no longer widens it: the rest
    H bias is +0.3%, it was +0.9% with the global chroma level and |r_y| up to 2.0%). Positions within
    0.5 % of L, t = 8 ms included (0.31 %; it was 1.64 %: the tip face, hit off its middle from a line
    that stopped short of it, was read 13 degrees off).
    """
    extraction, nodal, truth = _cached("tapered")
    L = truth["mesh"]["length_m"]
    rest = nodal.q[0].reshape(-1, 6)
    np.testing.assert_allclose(rest[:, 5], np.linspace(1.0, 0.5, 9), atol=0.005)  # measured 0.0026
    for frame in range(6):
        ref = np.array(truth["frames"][frame]["nodes"])
        got = nodal.q[frame].reshape(-1, 6)
        assert np.linalg.norm(got[:, :2] - ref[:, :2], axis=1).max() / L < 0.005
        ratio = np.linalg.norm(got[:, 4:6], axis=1) / np.linalg.norm(ref[:, 4:6], axis=1)
        assert np.abs(ratio - 1).max() < 0.015


def test_pneunet_pleats_do_not_bend_the_centreline():
    """Chambers on one side: the rest centreline stays straight (no zig-zag into the pleats), the thickness
    is the base layer's (H = 15 mm, found 0.9% thick), and node positions follow the bends; |r_y| within 2%
    at every bend (measured 0.14, 0.31, 0.46, 0.56, 0.79% at 0-120 degrees; 2.3% at 120 before the
    thickness was read at the gap floors)."""
    extraction, nodal, truth = _cached("pneunet")
    L = truth["mesh"]["length_m"]
    assert extraction.frames[0].pleated_side != 0
    assert extraction.height_m == pytest.approx(truth["mesh"]["height_m"], rel=0.015)
    rest = extraction.to_world(extraction.frames[0].centreline_px)
    assert np.abs(rest[:, 1]).max() < 0.5 / extraction.px_per_m  # within half a pixel of straight
    for frame, ref_frame in enumerate(truth["frames"]):
        ref = np.array(ref_frame["nodes"])
        got = nodal.q[frame].reshape(-1, 6)
        assert np.linalg.norm(got[:, :2] - ref[:, :2], axis=1).max() / L < 0.005
        ratio = np.linalg.norm(got[:, 4:6], axis=1) / np.linalg.norm(ref[:, 4:6], axis=1)
        assert np.abs(ratio - 1).max() < 0.02


def test_world_frame_and_times():
    extraction, _, truth = _cached("quarter_circle")
    assert extraction.fixed_end == "left" and extraction.times_given
    np.testing.assert_allclose(extraction.times_s, [f["time_s"] for f in truth["frames"]])
    rest = extraction.cloud.select(0)
    # at rest the spatial position equals the material position (origin at the clamp, x along the body)
    np.testing.assert_allclose(rest.spatial, rest.material, atol=0.003)
    assert np.abs(rest.material[:, 1]).max() <= extraction.height_m / 2 + 1e-9


def test_overlays(tmp_path):
    extraction, nodal, _ = _cached("quarter_circle")
    paths = write_overlays(extraction, nodal, tmp_path)
    assert [p.name for p in paths] == [f"overlay_frame_{k:03d}.png" for k in range(6)]
    assert read_image(paths[0]).shape == read_image(extraction.images[0]).shape


# --- bad input -----------------------------------------------------------------------------------------
def _folder(tmp_path, images):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for k, img in enumerate(images):
        write_image(folder / f"frame_{k:03d}.png", img)
    return folder


def _rest():
    return read_image(SAMPLES / "quarter_circle" / "frame_000.png")


def _expect(folder, fragment, options=ExtractOptions(scale_px_per_m=800.0)):
    with pytest.raises(ExtractionError) as info:
        extract_folder(folder, options)
    assert fragment in str(info.value), str(info.value)
    return str(info.value)


def test_unreadable_file(tmp_path):
    folder = _folder(tmp_path, [_rest()])
    (folder / "frame_001.png").write_bytes(b"not an image")
    assert "frame_001.png" in _expect(folder, "not a readable image")


def test_empty_image(tmp_path):
    img = _rest()
    blank = np.full_like(img, 200)
    assert "frame_000.png" in _expect(_folder(tmp_path, [blank]), "frame_000.png")


def test_two_bodies(tmp_path):
    img = _rest()
    img[300:460, 300:600] = img[60:220, 200:500]  # a second orange slab below the beam
    message = _expect(_folder(tmp_path, [img]), "two separate bodies")
    assert "frame_000.png" in message
    # the message says where both are, in photo pixels, so that the user can draw the --roi
    boxes = [tuple(map(int, b)) for b in re.findall(r"x (\d+)-(\d+), y (\d+)-(\d+)", message)]
    assert len(boxes) == 2 and "photo pixels" in message, message
    assert any(abs(x0 - 300) <= 6 and abs(x1 - 600) <= 6 and 294 <= y0 < y1 <= 466  # inside the slab's rows
               for x0, x1, y0, y1 in boxes), message


def test_body_cut_by_border(tmp_path):
    img = _rest()
    cut = np.ascontiguousarray(img[:, :400])
    assert "frame_000.png" in _expect(_folder(tmp_path, [cut]), "cut off by the image border")


def test_missing_scale(tmp_path):
    _expect(_folder(tmp_path, [_rest()]), "no scale given", ExtractOptions())


def test_images_of_different_sizes(tmp_path):
    img = _rest()
    folder = _folder(tmp_path, [img, np.ascontiguousarray(img[:400, :600])])
    assert "frame_001.png" in _expect(folder, "differs from")


def test_no_times_means_frame_index(tmp_path):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for k in (0, 5):
        shutil.copy(SAMPLES / "quarter_circle" / f"frame_{k:03d}.png", folder / f"frame_{k:03d}.png")
    extraction = extract_folder(folder, ExtractOptions(length_m=0.5))
    assert not extraction.times_given
    np.testing.assert_array_equal(extraction.times_s, [0.0, 1.0])
    assert extraction.length_m == 0.5
    assert extraction.px_per_m == pytest.approx(800.0, rel=0.005)  # the scale from --length


# --- through the CLI (cli/reconstruct.py, another helper's) ------------------------------------------------
def test_cli_photos_to_shapes(tmp_path):
    from typer.testing import CliRunner

    from msc.cli.main import app

    runner = CliRunner()
    out = tmp_path / "shapes.json"
    ok = runner.invoke(app, ["reconstruct", str(SAMPLES / "quarter_circle"), "--scale", "800", "--elements", "8",
                             "--out", str(out)])
    assert ok.exit_code == 0, ok.output
    shapes = json.loads(out.read_text())
    assert shapes["schema"] == "msc.shapes/1" and len(shapes["frames"]) == 6
    assert len(list((tmp_path / "shapes_overlays").glob("overlay_*.png"))) == 6
    bad = _folder(tmp_path / "bad_case", [_rest()]) if (tmp_path / "bad_case").mkdir() is None else None
    (bad / "frame_001.png").write_bytes(b"junk")
    out_bad = tmp_path / "bad.json"
    failed = runner.invoke(app, ["reconstruct", str(bad), "--scale", "800", "--elements", "8", "--out", str(out_bad)])
    assert failed.exit_code != 0
    assert "frame_001.png" in failed.output
    assert not out_bad.exists() and not (tmp_path / "bad_overlays").exists()


def test_mirrored_photos_give_the_same_shapes(tmp_path):
    """Fixed end on the right (photos flipped left-right): detected, and the world frame (x along the
    rest body, y up) gives the same nodal coordinates as the original photos."""
    folder = tmp_path / "mirrored"
    folder.mkdir()
    for k in (0, 3, 5):
        write_image(folder / f"frame_{k:03d}.png", np.ascontiguousarray(
            read_image(SAMPLES / "quarter_circle" / f"frame_{k:03d}.png")[:, ::-1]))
    extraction = extract_folder(folder, ExtractOptions(scale_px_per_m=800.0))
    assert extraction.fixed_end == "right"
    nodal = reconstruct(extraction.cloud, (8, extraction.length_m, extraction.height_m))
    _, original, _ = _cached("quarter_circle")
    np.testing.assert_allclose(nodal.q[:, 0::6], original.q[[0, 3, 5], 0::6], atol=0.002)
    np.testing.assert_allclose(nodal.q[:, 1::6], original.q[[0, 3, 5], 1::6], atol=0.002)


@pytest.mark.parametrize("content, fragment", [
    (b"image,time\nframe_000.png,0\nframe_001.png,nan\n", "row 2 time 'nan' is not a finite number"),
    (b"image,time\nframe_000.png,0\nframe_001.png,inf\n", "row 2 time 'inf' is not a finite number"),
    (b"\x92\xff\x00image,time\n", "cannot be read as CSV"),
])
def test_bad_frames_csv_names_the_table(tmp_path, content, fragment):
    folder = _folder(tmp_path, [_rest(), _rest()])
    (folder / "frames.csv").write_bytes(content)
    assert "frames.csv" in _expect(folder, fragment)
