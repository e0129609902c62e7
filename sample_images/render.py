"""Render photo-like images of a clamped soft beam with known ANCF ground truth.

Usage: ``python sample_images/render.py`` (writes the sample sets next to this script).

This is a data-generation script, not a pipeline stage: it uses numpy, the ANCF field of
``pipeline.ancf`` (r = S(x) e, so the drawn body is exactly the ground-truth field) and OpenCV only
for polygon filling, resizing, blurring and PNG/JPEG encoding.

Sets (each folder holds frame images, ``frames.csv`` (image,time), ``ground_truth.json`` in the
``msc.shapes/1`` layout and ``camera.json`` with the scale in px per m):

- ``quarter_circle``: the paper's straight beam (L = 0.5 m, H = 0.2 m, 8 elements) bending to the
  quarter circle of Sect. 9.2 at t = 0, 2, ..., 10 ms, nodal coordinates by the Eq. 33 law (Tables 1-2).
  ``quarter_circle_jpeg`` is the same set encoded as JPEG (quality 80).
- ``tapered``: the tapered beam of Fig. 13 (0.2 m -> 0.1 m) bent by the Eq. 34 law (JPEG).
- ``pneunet``: a PneuNet-sized actuator (L = 0.112 m, H = 0.015 m) with chambers sticking out on one
  side, at rest and bent to constant-curvature arcs of 30, 60, 90 and 120 degrees (PNG).

Every image has a lighting gradient and vignette, a soft shadow, a dark clamp with its mount at the
fixed (left) end, Gaussian blur, sensor noise and, for the JPEG sets, compression artefacts.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from pipeline.ancf import Mesh, position_at  # noqa: E402

HERE = Path(__file__).resolve().parent
SUPERSAMPLE = 4


# --- ground-truth nodal coordinates ---------------------------------------------------------------
def quarter_circle_q(mesh: Mesh, time_s: float, period_s: float = 0.010, radius_m: float = 0.25) -> np.ndarray:
    """Eq. 33 law: q(t) = q_o + (t/T)^2 (q_final - q_o); the final nodes lie on a circle of radius R1."""
    theta = np.linspace(0.0, np.pi / 2, mesh.n_nodes)
    ref = mesh.reference.reshape(-1, 6)
    r_y2 = ref[:, 5]  # initial thickness ratio (r_y2)_o (1 for the straight beam, Eq. 34 for the tapered one)
    final = np.stack([radius_m * np.sin(theta), -radius_m * (1 - np.cos(theta)), np.cos(theta), -np.sin(theta),
                      r_y2 * np.sin(theta), r_y2 * np.cos(theta)], 1)
    s = (time_s / period_s) ** 2
    return ((1 - s) * ref + s * final).ravel()


def arc_q(mesh: Mesh, bend_rad: float) -> np.ndarray:
    """Inextensible constant-curvature bend towards -x2 by the angle bend_rad (exact arc nodes)."""
    x1 = mesh.node_x1
    L = mesh.length_m
    theta = -bend_rad * x1 / L  # tangent angle, clockwise bend
    if abs(bend_rad) < 1e-12:
        pos = np.stack([x1, 0 * x1], 1)
    else:
        rho = L / bend_rad
        pos = np.stack([rho * np.sin(-theta), -rho * (1 - np.cos(theta))], 1)
    t = np.stack([np.cos(theta), np.sin(theta)], 1)
    n = np.stack([-np.sin(theta), np.cos(theta)], 1)
    return np.concatenate([pos, t, n], 1).ravel()


def natural_speed(mesh: Mesh, q: np.ndarray, iterations: int = 30) -> np.ndarray:
    """Same nodal positions, r_x directions and r_y, with |r_x| set to the speed of the drawn curve.

    A photo shows the body's shape, not how the material is spread along it. With unit nodal tangents
    on a shortened arc (Eq. 33 at t = T: elements of arc length 0.785 l), the Hermite field runs fast at
    the nodes and slow between them, an artefact no photo can show. The images are drawn from the field
    whose |r_x| at each node is the mean arc length per unit x1 of its elements; everything a photo
    shows (positions, tangent directions, thickness and cross-section directions at the nodes) is the
    paper's. ground_truth.json keeps the paper's coordinates.
    """
    nodes = q.reshape(-1, 6).copy()
    direction = nodes[:, 2:4] / np.linalg.norm(nodes[:, 2:4], axis=1, keepdims=True)
    x1 = np.linspace(0, mesh.length_m, 40 * mesh.n_elements + 1)
    for _ in range(iterations):
        c = position_at(mesh, nodes.ravel(), x1, np.zeros_like(x1))
        seg = np.linalg.norm(np.diff(c, axis=0), axis=1).reshape(mesh.n_elements, -1).sum(1) / mesh.element_length_m
        speed = np.r_[seg[0], 0.5 * (seg[1:] + seg[:-1]), seg[-1]]
        nodes[:, 2:4] = direction * speed[:, None]
    return nodes.ravel()


# --- drawing --------------------------------------------------------------------------------------
class Camera:
    def __init__(self, size_px: tuple[int, int], px_per_m: float, origin_px: tuple[float, float]):
        self.width, self.height = size_px
        self.px_per_m = float(px_per_m)
        self.origin = np.asarray(origin_px, float)

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, float)
        return np.stack([self.origin[0] + xy[..., 0] * self.px_per_m, self.origin[1] - xy[..., 1] * self.px_per_m], -1)

    def coverage(self, polygons_m: list[np.ndarray]) -> np.ndarray:
        """Area coverage in [0, 1] of the union of polygons (world m), supersampled so edges are area-true."""
        f = SUPERSAMPLE
        hi = np.zeros((self.height * f, self.width * f), np.uint8)
        shift = 4
        pts = [np.round(((self.to_px(p) + 0.5) * f - 0.5) * (1 << shift)).astype(np.int32) for p in polygons_m]
        for p in pts:  # one call per polygon: fillPoly with several polygons leaves their overlap empty
            cv2.fillPoly(hi, [p], 255, lineType=cv2.LINE_8, shift=shift)
        return cv2.resize(hi, (self.width, self.height), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0


def body_polygon(mesh: Mesh, q: np.ndarray, n: int = 600) -> np.ndarray:
    L, H = mesh.length_m, mesh.height_m
    x1 = np.linspace(0, L, n)
    x2 = np.linspace(-H / 2, H / 2, n // 4)
    x1s = np.concatenate([x1, np.full_like(x2, L), x1[::-1], np.zeros_like(x2)])
    x2s = np.concatenate([np.full_like(x1, -H / 2), x2, np.full_like(x1, H / 2), x2[::-1]])
    return position_at(mesh, q, x1s, x2s)


def chamber_polygons(mesh: Mesh, q: np.ndarray, starts_m, width_m: float, height_m: float) -> list[np.ndarray]:
    """PneuNet chambers: material rectangles x1 in [a, a + w], x2 in [H/2 - overlap, H/2 + h] through the field."""
    H = mesh.height_m
    out = []
    for a in starts_m:
        x1 = np.linspace(a, a + width_m, 40)
        x2 = np.linspace(H / 2 - 0.1 * H, H / 2 + height_m, 20)
        x1s = np.concatenate([x1, np.full_like(x2, a + width_m), x1[::-1], np.full_like(x2, a)])
        x2s = np.concatenate([np.full_like(x1, x2[0]), x2, np.full_like(x1, x2[-1]), x2[::-1]])
        out.append(position_at(mesh, q, x1s, x2s))
    return out


def rectangle(x0, y0, x1, y1) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


def photo(cam: Camera, body: list[np.ndarray], clamp: list[np.ndarray], body_bgr, rng: np.random.Generator,
          shadow_px=(7, 9), dots: list[np.ndarray] = (), dot_bgr=(60, 170, 40),
          paper: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """One photo. dots: polygons (world m) painted on the body in dot_bgr; paper: (coverage, reflectance)
    of a printed sheet lying flat on the board (``marker_layer``)."""
    h, w = cam.height, cam.width
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    # lighting: a linear ramp (brighter top-left) and a vignette
    light = 0.80 + 0.22 * (1 - xx / w) * 0.6 + 0.22 * (1 - yy / h) * 0.4
    light *= 1 - 0.25 * (((xx - w / 2) / w) ** 2 + ((yy - h / 2) / h) ** 2)
    background = np.array([205, 212, 215], np.float32)  # a pale grey board (BGR)
    img = background[None, None, :] * light[..., None]
    if paper is not None:  # a printed sheet flat on the board: lit like the board, no shadow of its own
        cover, value = paper
        img = img * (1 - cover[..., None]) + (value * light)[..., None]
    body_alpha = cam.coverage(body)
    # soft shadow of the body and the clamp on the board
    shadow = cv2.GaussianBlur(np.maximum(body_alpha, cam.coverage(clamp)), (0, 0), 6)
    shadow = np.roll(shadow, shadow_px, axis=(0, 1))
    img *= (1 - 0.30 * shadow)[..., None]
    # the body: coloured silicone with a shading gradient along the image
    shade = (0.85 + 0.2 * light)[..., None]
    img = img * (1 - body_alpha[..., None]) + np.asarray(body_bgr, np.float32) * shade * body_alpha[..., None]
    if dots:
        dot_alpha = cam.coverage(dots)[..., None]
        img = img * (1 - dot_alpha) + np.asarray(dot_bgr, np.float32) * shade * dot_alpha
    # the clamp (dark steel) in front of everything at the fixed end
    clamp_alpha = cam.coverage(clamp)[..., None]
    img = img * (1 - clamp_alpha) + np.array([38, 36, 34], np.float32) * light[..., None] * clamp_alpha
    img = cv2.GaussianBlur(img, (0, 0), 0.9)
    img += rng.normal(0, 2.5, img.shape[:2])[..., None]  # sensor noise (luminance; keeps the PNGs small)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_set(folder: Path, mesh: Mesh, times_s, qs, cam: Camera, images: list[np.ndarray], ext: str,
              description: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("frame_*"):
        old.unlink()
    rows = ["image,time"]
    for k, (t, img) in enumerate(zip(times_s, images)):
        name = f"frame_{k:03d}.{ext}"
        params = [cv2.IMWRITE_JPEG_QUALITY, 80] if ext == "jpg" else [cv2.IMWRITE_PNG_COMPRESSION, 9]
        ok, buf = cv2.imencode("." + ext, img, params)
        assert ok
        write_atomic(folder / name, buf.tobytes())
        rows.append(f"{name},{t:.6g}")
    write_atomic(folder / "frames.csv", ("\n".join(rows) + "\n").encode())
    truth = {
        "schema": "msc.shapes/1",
        "description": description,
        "drawn_from": "the field of these nodal coordinates with |r_x| at each node set to the drawn curve's "
                      "speed (render.natural_speed); positions, r_x directions and r_y are as listed",
        "mesh": {"n_elements": mesh.n_elements, "length_m": mesh.length_m, "height_m": mesh.height_m,
                 "width_m": mesh.width_m},
        "coordinates": ["x", "y", "r_x1", "r_x2", "r_y1", "r_y2"],
        "frames": [{"time_s": float(t), "nodes": np.round(q.reshape(-1, 6), 12).tolist()} for t, q in zip(times_s, qs)],
    }
    write_atomic(folder / "ground_truth.json", (json.dumps(truth, indent=1) + "\n").encode())
    camera = {"px_per_m": cam.px_per_m, "origin_px": cam.origin.tolist(), "image_size_px": [cam.width, cam.height],
              "fixed_end": "left", "world_frame": "origin at the fixed-end centreline point, x along the rest body, "
              "y up; pixel (u, v) = origin_px + px_per_m * (x, -y)"}
    write_atomic(folder / "camera.json", (json.dumps(camera, indent=1) + "\n").encode())


def clamp_shapes(half_height_m: float, depth_m: float, mount_to_m: float) -> list[np.ndarray]:
    """A clamp block just left of x = 0 (the body's root face touches it) and a mount bar to the image edge."""
    a = half_height_m
    return [rectangle(-depth_m, -a, 0.0, a), rectangle(mount_to_m, -0.25 * a, -depth_m, 0.25 * a)]


# --- optional extras: an ArUco marker for the scale, coloured dots for marker mode -------------------
ARUCO_DICTIONARY = "DICT_4X4_50"  # the dictionary pipeline.extract looks for


def marker_layer(cam: Camera, side_m: float, centre_m, angle_deg: float = 0.0, marker_id: int = 7,
                 quiet_modules: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """An ArUco DICT_4X4_50 marker printed on white paper, lying flat in the body's plane.

    side_m is the side of the black square (the marker's 6 x 6 modules, border included), the size
    ``--marker-size`` is given. Returns (coverage (h, w) in [0, 1], premultiplied reflectance (h, w)
    in grey levels) of the sheet, area-true like ``Camera.coverage``.
    """
    aruco = cv2.aruco
    dictionary = aruco.getPredefinedDictionary(getattr(aruco, ARUCO_DICTIONARY))
    module_px = 40
    bits = aruco.generateImageMarker(dictionary, marker_id, 6 * module_px, borderBits=1)
    q = int(round(quiet_modules * module_px))
    sheet = np.pad(bits, q, constant_values=255).astype(np.float32)
    n = sheet.shape[0]
    sheet_m = side_m * n / (6 * module_px)
    value = np.where(sheet > 127, 240.0, 22.0).astype(np.float32)  # paper white, printed black (grey levels)
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    rot = np.array([[c, -s], [s, c]])

    def hi(xy_edge):  # sheet edge coordinates (x right, y down, 0..n) -> supersampled image px
        local = (np.asarray(xy_edge, float) / n - 0.5) * sheet_m * np.array([1.0, -1.0])
        world = np.asarray(centre_m, float) + local @ rot.T
        return (cam.to_px(world) + 0.5) * SUPERSAMPLE - 0.5

    src = np.array([[0, 0], [n, 0], [0, n]], np.float32) - 0.5  # pixel-centre coordinates of the corners
    dst = hi(np.array([[0, 0], [n, 0], [0, n]])).astype(np.float32)
    m = cv2.getAffineTransform(src, dst)
    size = (cam.width * SUPERSAMPLE, cam.height * SUPERSAMPLE)
    cover_hi = cv2.warpAffine(np.ones_like(value), m, size, flags=cv2.INTER_LINEAR, borderValue=0.0)
    value_hi = cv2.warpAffine(value, m, size, flags=cv2.INTER_LINEAR, borderValue=0.0)
    shape = (cam.width, cam.height)
    return (cv2.resize(cover_hi, shape, interpolation=cv2.INTER_AREA),
            cv2.resize(value_hi, shape, interpolation=cv2.INTER_AREA))


def dot_polygons(mesh: Mesh, q: np.ndarray, x1_m, radius_m: float, x2_m: float = 0.0, n: int = 48) -> list[np.ndarray]:
    """Round dots painted on the body at material points (x1, x2): material circles through the field."""
    phi = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return [position_at(mesh, q, a + radius_m * np.cos(phi), x2_m + radius_m * np.sin(phi)) for a in x1_m]


def render_quarter_circle(folder: Path, ext: str = "png", frames=range(6), body_bgr=(40, 110, 225),
                          marker_size_m: float | None = None, marker_centre_m=(0.58, -0.365),
                          marker_angle_deg: float = 12.0, dots_x1_m=None, dot_radius_m: float = 0.012,
                          dot_bgr=(60, 170, 40), seed: int = 20210) -> Path:
    """The quarter-circle set (Sect. 9.2, Eq. 33) with optional extras, written to `folder`.

    marker_size_m: an ArUco DICT_4X4_50 marker of that side lies flat beside the body (bottom right);
    dots_x1_m: coloured dots on the centre line (x2 = 0) at those material x1 (m), listed in
    ``markers.csv``; frames: indices into t = 0, 2, ..., 10 ms. Deterministic for a given seed.
    ``camera.json`` states the true scale; the extras are recorded there too.
    """
    folder = Path(folder)
    rng = np.random.default_rng(seed)
    mesh = Mesh.straight(8, 0.5, 0.2, 0.015)
    cam = Camera((640, 480), 800.0, (110.0, 130.0))
    times = (np.arange(6) * 0.002)[list(frames)]
    qs = [quarter_circle_q(mesh, t) for t in times]
    clamp = clamp_shapes(0.13, 0.05, -0.3)
    paper = None if marker_size_m is None else marker_layer(cam, marker_size_m, marker_centre_m, marker_angle_deg)
    imgs = []
    for q in qs:
        drawn = natural_speed(mesh, q)
        dots = [] if dots_x1_m is None else dot_polygons(mesh, drawn, dots_x1_m, dot_radius_m)
        imgs.append(photo(cam, [body_polygon(mesh, drawn)], clamp, body_bgr, rng, dots=dots, dot_bgr=dot_bgr,
                          paper=paper))
    desc = "paper Sect. 9.2: straight beam bent to a quarter circle (Eq. 33, R1 = 0.25 m, T = 10 ms)"
    write_set(folder, mesh, times, qs, cam, imgs, ext, desc)
    camera = json.loads((folder / "camera.json").read_text())
    if marker_size_m is not None:
        camera["aruco"] = {"dictionary": ARUCO_DICTIONARY, "side_m": marker_size_m, "centre_m": list(marker_centre_m),
                           "angle_deg": marker_angle_deg}
    if dots_x1_m is not None:
        write_atomic(folder / "markers.csv", ("x1\n" + "".join(f"{a:.6g}\n" for a in dots_x1_m)).encode())
        camera["dots"] = {"x1_m": [float(a) for a in dots_x1_m], "radius_m": dot_radius_m, "bgr": list(dot_bgr)}
    write_atomic(folder / "camera.json", (json.dumps(camera, indent=1) + "\n").encode())
    return folder


def render_all() -> None:
    rng = np.random.default_rng(20210)
    # quarter circle (Sect. 9.2): 640x480 at 800 px/m
    mesh = Mesh.straight(8, 0.5, 0.2, 0.015)
    cam = Camera((640, 480), 800.0, (110.0, 130.0))
    times = np.arange(6) * 0.002
    qs = [quarter_circle_q(mesh, t) for t in times]
    clamp = clamp_shapes(0.13, 0.05, -0.3)
    imgs = [photo(cam, [body_polygon(mesh, natural_speed(mesh, q))], clamp, (40, 110, 225), rng) for q in qs]
    desc = "paper Sect. 9.2: straight beam bent to a quarter circle (Eq. 33, R1 = 0.25 m, T = 10 ms)"
    write_set(HERE / "quarter_circle", mesh, times, qs, cam, imgs, "png", desc)
    write_set(HERE / "quarter_circle_jpeg", mesh, times, qs, cam, imgs, "jpg", desc + ", JPEG quality 80")
    # tapered beam (Fig. 13, Eq. 34)
    mesh = Mesh.tapered(8, 0.5, 0.2, 0.1, 0.015)
    qs = [quarter_circle_q(mesh, t) for t in times]
    imgs = [photo(cam, [body_polygon(mesh, natural_speed(mesh, q))], clamp, (150, 120, 30), rng) for q in qs]
    write_set(HERE / "tapered", mesh, times, qs, cam, imgs, "jpg",
              "paper Fig. 13/14: tapered beam 0.2 m -> 0.1 m bent to a tapered quarter circle (Eq. 34), JPEG")
    # PneuNet-sized actuator with chambers on the +x2 side, bending towards -x2
    mesh = Mesh.straight(8, 0.112, 0.015, 0.02)
    cam = Camera((640, 480), 3500.0, (110.0, 130.0))
    bends = np.radians([0, 30, 60, 90, 120])
    qs = [arc_q(mesh, b) for b in bends]
    starts = 0.008 + 0.0095 * np.arange(11)
    clamp = clamp_shapes(0.013, 0.012, -0.04)
    imgs = [photo(cam, [body_polygon(mesh, q)] + chamber_polygons(mesh, q, starts, 0.0075, 0.008), clamp,
                  (120, 90, 215), rng, shadow_px=(5, 6)) for q in qs]
    write_set(HERE / "pneunet", mesh, np.arange(len(bends)) * 0.5, qs, cam, imgs, "png",
              "PneuNet-sized actuator (chambers on the +x2 side) bent to arcs of 0, 30, 60, 90, 120 degrees")


if __name__ == "__main__":
    render_all()
