"""Photos -> point clouds: segmentation, centreline, thickness and material coordinates (paper Sect. 9.1).

The only module that imports OpenCV. A folder of photos of one soft body, fixed at one end, taken by a
fixed camera in front of a plain background, becomes one ``PointCloud`` over all frames:

1. images in a stable order (``frames.csv`` with ``image,time`` columns, else file names in natural
   order with time = frame index in s, flagged ``times_given=False``);
2. segmentation: automatic (Otsu on the feature that separates best, chroma distance from the
   background colour or lightness above the background; a dark clamp, a shadow or a black-and-white
   ArUco marker have neither) or a user HSV range; morphology; the largest component;
3. centreline from the fixed to the free end: skeleton of a downsampled mask (longest path), then
   sub-pixel re-centring between the edge crossings along each normal, growing to both end faces;
   a pleated side (PneuNet chambers) is replaced by its lower envelope so the centreline stays smooth;
4. world frame (origin at the fixed-end centreline point of the rest frame, x along the rest body,
   y up, m) and scale (--scale, an ArUco DICT_4X4_50 marker, or the rest length);
5. material coordinates of sampled body pixels: x1 from the arc length of the nearest centreline
   point, mapped so that the rest length is L; x2 = (signed normal offset) * H / (local thickness).

See docs/extract.md for the options and the assumptions.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy import interpolate, ndimage
from scipy.signal import savgol_filter
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path
from scipy.spatial import cKDTree

from . import atomic
from .artifacts import NodalFrames, PointCloud
from .record import NULL_RECORDER, Recorder

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
ARUCO_DICTIONARY = "DICT_4X4_50"
FIXED_ENDS = ("left", "right", "top", "bottom")
STRETCH_MODELS = ("thickness", "uniform")

#: A second component at least this fraction of the largest one's area counts as a second body.
SECOND_BODY_FRACTION = 0.15
#: Smallest body, as a fraction of the image area.
MIN_BODY_FRACTION = 0.002
#: Otsu separability (between-class / total variance) below which an image holds no clear body.
MIN_SEPARABILITY = 0.75
#: Centreline sample spacing for the fitting passes (px) and for the final dense centreline (px).
COARSE_STEP_PX = 2.0
DENSE_STEP_PX = 1.0
#: Step (px) of the normal and ray profiles.
PROFILE_STEP_PX = 1.0
#: Smoothing (px) of the binary --color-range mask: its pixel staircase must not tilt the edge directions
#: that tell a long side from an end face.
HSV_EDGE_SIGMA_PX = 1.5
#: Local half-level edges: the body and background levels are read EDGE_SIDE_PX inside and outside the
#: first crossing, averaged over EDGE_SIDE_WIDTH_PX; the profile step is EDGE_STEP_PX.
EDGE_SIDE_PX = 4.0
EDGE_SIDE_WIDTH_PX = 1.5
EDGE_STEP_PX = 0.5


class ExtractionError(ValueError):
    """A photo (or the folder) cannot be turned into points; the message names the file and the fix."""


@dataclass(frozen=True)
class ExtractOptions:
    """How to read the photos.

    scale_px_per_m: pixels per metre in the object plane; marker_size_m: side of an ArUco
    DICT_4X4_50 marker in view; length_m: rest length L (also the scale when nothing else is given,
    the first photo must then show the body straight at rest). fixed_end: 'left', 'right', 'top',
    'bottom' or None (detected from the rest frame). color_range: ((h, s, v), (h, s, v)) HSV low and
    high (OpenCV ranges: h 0-179) or None for automatic segmentation. markers: read ``markers.csv``
    (x1 per dot, m) and use coloured dots on the body for the x1 correspondence.
    stretch: how arc length maps to x1 in the deformed frames: 'thickness' (the local stretch along
    the body equals the local thickness ratio, as in the paper's Eq. 33-34 where the nodal gradient
    matrices are scaled rotations) or 'uniform' (x1 proportional to arc length).
    points_per_frame: about how many body pixels are sampled per frame.
    """

    scale_px_per_m: float | None = None
    marker_size_m: float | None = None
    length_m: float | None = None
    fixed_end: str | None = None
    color_range: tuple[tuple[int, int, int], tuple[int, int, int]] | None = None
    markers: bool = False
    stretch: str = "thickness"
    points_per_frame: int = 4000


@dataclass(frozen=True)
class FrameGeometry:
    """What was found in one photo (pixel coordinates (u, v), v down; arrays along the centreline).

    centreline_px: (n, 2) from the fixed to the free end, DENSE_STEP_PX apart; arc_px: (n,) arc length;
    thickness_px: (n,) local thickness; x1_m: (n,) material coordinate of each sample; outline_px:
    (m, 2) outer contour of the mask; pleated_side: 0 (none), +1 or -1 (side of +x2 or -x2).
    """

    image: Path
    centreline_px: NDArray
    arc_px: NDArray
    thickness_px: NDArray
    x1_m: NDArray
    outline_px: NDArray
    pleated_side: int = 0


@dataclass(frozen=True)
class Extraction:
    """All frames of a folder as one point cloud, plus the pixel geometry for overlays.

    World (X, Y) in m from pixels (u, v): [X, Y] = axes @ ([u, -v] - origin_math) / px_per_m, with
    origin_math = [u0, -v0] of the rest frame's fixed-end centreline point.
    """

    cloud: PointCloud
    length_m: float
    height_m: float
    images: list[Path]
    times_s: NDArray
    times_given: bool
    px_per_m: float
    origin_px: NDArray  # (2,) (u, v)
    axes: NDArray  # (2, 2) rows: world x and y directions in math pixel coordinates (u, -v)
    fixed_end: str
    feature: str
    frames: tuple[FrameGeometry, ...] = field(repr=False, default=())

    def to_world(self, px: NDArray) -> NDArray:
        """Pixel (u, v) (..., 2) -> world (X, Y) in m (..., 2)."""
        px = np.asarray(px, float)
        rel = np.stack([px[..., 0] - self.origin_px[0], self.origin_px[1] - px[..., 1]], -1)
        return rel @ self.axes.T / self.px_per_m

    def to_px(self, world: NDArray) -> NDArray:
        """World (X, Y) in m (..., 2) -> pixel (u, v) (..., 2)."""
        rel = np.asarray(world, float) @ self.axes * self.px_per_m
        return np.stack([self.origin_px[0] + rel[..., 0], self.origin_px[1] - rel[..., 1]], -1)

    def directions_to_px(self, vectors: NDArray) -> NDArray:
        """World direction vectors (..., 2) -> pixel displacement per metre (..., 2)."""
        rel = np.asarray(vectors, float) @ self.axes * self.px_per_m
        return np.stack([rel[..., 0], -rel[..., 1]], -1)


# --- loading ---------------------------------------------------------------------------------------
def _natural_key(path: Path):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def list_frames(folder: Path) -> tuple[list[Path], NDArray, bool]:
    """Images of a folder in order, their times in s and whether the times came from frames.csv."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ExtractionError(f"{folder}: not a folder; give the folder that holds the photos")
    table = folder / "frames.csv"
    if table.is_file():
        try:
            with open(table, newline="", encoding="utf-8-sig") as fh:
                rows = list(csv.DictReader(fh))
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise ExtractionError(f"{table}: cannot be read as CSV ({exc}); save it as UTF-8 text with columns "
                                  "image,time") from None
        if not rows or "image" not in rows[0]:
            raise ExtractionError(f"{table}: needs an 'image' column (and optionally 'time' in s), one row per photo")
        images, times = [], []
        for k, row in enumerate(rows):
            path = folder / (row.get("image") or "").strip()
            if not path.is_file():
                raise ExtractionError(f"{table}: row {k + 1} names {path.name!r}, which is not in {folder}; fix the row")
            images.append(path)
            if "time" in row and (row["time"] or "").strip():
                try:
                    times.append(float(row["time"]))
                except ValueError:
                    raise ExtractionError(f"{table}: row {k + 1} time {row['time']!r} is not a number (s)") from None
                if not np.isfinite(times[-1]):
                    raise ExtractionError(f"{table}: row {k + 1} time {row['time']!r} is not a finite number (s)")
        if times and len(times) != len(images):
            raise ExtractionError(f"{table}: give a time for every row or for none")
        if times:
            t = np.asarray(times)
            if np.any(np.diff(t) <= 0):
                raise ExtractionError(f"{table}: times must increase from row to row")
            return images, t, True
        return images, np.arange(len(images), dtype=float), False
    images = sorted((p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
                    key=_natural_key)
    if not images:
        raise ExtractionError(f"{folder}: no images (PNG or JPEG) found; put the photos there or add frames.csv")
    return images, np.arange(len(images), dtype=float), False


def read_image(path: Path) -> NDArray:
    """BGR uint8 image; ExtractionError if the file cannot be decoded."""
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as exc:
        raise ExtractionError(f"{path}: cannot be read ({exc.strerror}); check the file") from None
    img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise ExtractionError(f"{path}: is not a readable image (PNG or JPEG expected); replace or remove it")
    return img


def write_image(path: Path, img: NDArray) -> Path:
    """Encode an image by its suffix (PNG, JPEG) and write it atomically (temp file, then os.replace)."""
    path = Path(path)
    ok, buf = cv2.imencode(path.suffix or ".png", np.asarray(img))
    if not ok:
        raise ExtractionError(f"{path}: could not encode the image")
    return atomic.write_bytes(path, buf.tobytes())


# --- segmentation ----------------------------------------------------------------------------------
def _otsu(values: NDArray) -> tuple[float, float]:
    """Otsu level and separability (between-class over total variance) of float values."""
    lo, hi = float(values.min()), float(values.max())
    if hi - lo < 1e-6:
        return lo, 0.0
    hist, edges = np.histogram(values, bins=256, range=(lo, hi))
    p = hist / hist.sum()
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(p)
    m = np.cumsum(p * centres)
    mt = m[-1]
    var_t = float(np.sum(p * (centres - mt) ** 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mt * w0 - m) ** 2 / (w0 * (1 - w0))
    between = np.nan_to_num(between[:-1])
    k = int(np.argmax(between))
    return float(edges[k + 1]), float(between[k] / var_t) if var_t > 0 else 0.0


def _border_pixels(img: NDArray) -> NDArray:
    return np.concatenate([img[0], img[-1], img[:, 0], img[:, -1]])


class Segmenter:
    """Turns a BGR image into a float feature (body high) and its level; chosen on the rest frame."""

    def __init__(self, rest: NDArray, path: Path, color_range=None):
        self.color_range = color_range
        self._projection: NDArray | None = None  # (1, 4) BGR -> linear edge feature, set on the rest frame
        if color_range is not None:
            self.name, self.level, self.edge_level = "hsv_range", 0.5, 0.5
            return
        lab = cv2.cvtColor(rest, cv2.COLOR_BGR2LAB).astype(np.float32)
        self.background = np.median(_border_pixels(lab), axis=0)
        best = None
        for name in ("chroma", "lightness"):
            f = self._feature(lab, name)
            small = f[::2, ::2].ravel()
            level, eta = _otsu(small)
            body = small > level
            # the body is the class that does not fill the border
            if np.mean(_border_pixels(f) > level) > 0.5:
                continue
            if best is None or eta > best[2]:
                best = (name, level, eta, body.mean())
        if best is None or best[2] < MIN_SEPARABILITY:
            raise ExtractionError(
                f"{path}: no body stands out from the background (separability "
                f"{0 if best is None else best[2]:.2f}); photograph the body against a plain background or give "
                "--color-range")
        self.name, self.level, self.separability = best[0], best[1], best[2]
        self.edge_level = self.level
        f = self.feature(rest)
        inside = cv2.erode((f > self.level).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
        outside = cv2.erode((f <= self.level).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
        if inside.any() and outside.any():
            # sub-pixel edges at half-way between body and background (Otsu's level need not be)
            self.edge_level = 0.5 * (float(np.median(f[inside])) + float(np.median(f[outside])))

    def _feature(self, lab: NDArray, name: str) -> NDArray:
        if name == "chroma":
            return np.hypot(lab[..., 1] - self.background[1], lab[..., 2] - self.background[2])
        return lab[..., 0] - self.background[0]

    def linear(self, img: NDArray, mask: NDArray) -> NDArray | None:
        """The photo projected on the body-minus-background colour (BGR), background 0 and body 1 on the
        rest frame: linear in the body's area coverage, so its local half level marks an edge. The colours
        are the medians inside and outside `mask` on the first call (the rest frame); None if they differ by
        less than 20 levels."""
        if self._projection is None:
            pixels = img[::2, ::2].reshape(-1, 3).astype(np.float32)  # every 4th pixel is plenty for a median
            inside = cv2.erode(mask, np.ones((7, 7), np.uint8))[::2, ::2].ravel() > 0
            outside = cv2.dilate(mask, np.ones((7, 7), np.uint8))[::2, ::2].ravel() == 0
            if not (inside.any() and outside.any()):
                return None
            body, background = np.median(pixels[inside], axis=0), np.median(pixels[outside], axis=0)
            d = body - background
            if float(np.linalg.norm(d)) < 20.0:
                self._projection = np.zeros((1, 4), np.float32)
            else:
                d = d / float(d @ d)
                self._projection = np.r_[d, -float(background @ d)].astype(np.float32)[None, :]
        if not self._projection.any():
            return None
        return cv2.GaussianBlur(cv2.transform(img.astype(np.float32), self._projection), (0, 0), 0.7)

    def feature(self, img: NDArray) -> NDArray:
        if self.color_range is not None:
            hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
            low, high = (np.asarray(c, np.uint8) for c in self.color_range)
            return cv2.GaussianBlur(cv2.inRange(hsv, low, high).astype(np.float32) / 255.0, (0, 0), HSV_EDGE_SIGMA_PX)
        f = self._feature(cv2.cvtColor(img, cv2.COLOR_BGR2LAB).astype(np.float32), self.name)
        return cv2.GaussianBlur(f, (0, 0), 0.7)


def body_mask(feature: NDArray, level: float, path: Path) -> NDArray:
    """The body's filled mask (uint8 0/255): threshold, morphology, the one large component."""
    raw = (feature > level).astype(np.uint8) * 255
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    m = cv2.morphologyEx(cv2.morphologyEx(raw, cv2.MORPH_OPEN, k), cv2.MORPH_CLOSE, k)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    if n <= 1 or areas.max() < MIN_BODY_FRACTION * m.size:
        raise ExtractionError(f"{path}: no body found (largest blob {0 if n <= 1 else int(areas.max())} px); "
                              "check the photo, the lighting or --color-range")
    order = np.argsort(areas)[::-1]
    if len(order) > 1 and areas[order[1]] >= SECOND_BODY_FRACTION * areas[order[0]]:
        raise ExtractionError(
            f"{path}: two separate bodies found ({int(areas[order[0]])} and {int(areas[order[1]])} px); "
            "show one body only (crop the photo or cover the other object), or give --color-range")
    label = 1 + order[0]
    mask = np.where(labels == label, 255, 0).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    filled = cv2.drawContours(np.zeros_like(mask), contours, -1, 255, -1)
    sides = {"top": filled[0], "bottom": filled[-1], "left": filled[:, 0], "right": filled[:, -1]}
    cut = [s for s, line in sides.items() if line.any()]
    if cut:
        raise ExtractionError(f"{path}: the body is cut off by the image border ({', '.join(cut)}); "
                              "frame the photo so that the whole body is in view")
    return filled


# --- centreline ------------------------------------------------------------------------------------
def _thin(mask: NDArray) -> NDArray:
    """Zhang-Suen thinning of a 0/1 image (vectorized; cv2.ximgproc is not in the headless wheel)."""
    im = np.pad((mask > 0).astype(np.uint8), 1)
    while True:
        changed = False
        for step in (0, 1):
            c = im[1:-1, 1:-1]
            p2, p3, p4, p5 = im[:-2, 1:-1], im[:-2, 2:], im[1:-1, 2:], im[2:, 2:]
            p6, p7, p8, p9 = im[2:, 1:-1], im[2:, :-2], im[1:-1, :-2], im[:-2, :-2]
            ring = (p2, p3, p4, p5, p6, p7, p8, p9, p2)
            a = sum(((ring[i] == 0) & (ring[i + 1] == 1)).astype(np.uint8) for i in range(8))
            b = p2.astype(np.uint8) + p3 + p4 + p5 + p6 + p7 + p8 + p9
            if step == 0:
                cond = ((p2 * p4 * p6) == 0) & ((p4 * p6 * p8) == 0)
            else:
                cond = ((p2 * p4 * p8) == 0) & ((p2 * p6 * p8) == 0)
            remove = (c == 1) & (b >= 2) & (b <= 6) & (a == 1) & cond
            if remove.any():
                c[remove] = 0
                changed = True
        if not changed:
            return im[1:-1, 1:-1]


def _longest_path(skel: NDArray) -> NDArray:
    """Ordered (u, v) points of the longest geodesic path through a skeleton."""
    ys, xs = np.nonzero(skel)
    if len(xs) < 2:
        return np.stack([xs, ys], 1).astype(float)
    index = -np.ones(skel.shape, int)
    index[ys, xs] = np.arange(len(xs))
    rows, cols, weights = [], [], []
    h, w = skel.shape
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        y2, x2 = ys + dy, xs + dx
        ok = (y2 < h) & (x2 >= 0) & (x2 < w)
        j = index[y2[ok], x2[ok]]
        valid = j >= 0
        rows.append(np.flatnonzero(ok)[valid])
        cols.append(j[valid])
        weights.append(np.full(int(valid.sum()), np.hypot(dy, dx)))
    graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(len(xs), len(xs))).tocsr()
    d0 = shortest_path(graph, directed=False, indices=0)
    a = int(np.argmax(np.where(np.isinf(d0), -1, d0)))
    da, pred = shortest_path(graph, directed=False, indices=a, return_predecessors=True)
    b = int(np.argmax(np.where(np.isinf(da), -1, da)))
    path = [b]
    while path[-1] != a and pred[path[-1]] >= 0:
        path.append(int(pred[path[-1]]))
    return np.stack([xs[path], ys[path]], 1).astype(float)


def _arc(points: NDArray) -> NDArray:
    return np.r_[0.0, np.cumsum(np.hypot(*np.diff(points, axis=0).T))]


def _resample(points: NDArray, step: float, smooth: float = 0.0) -> tuple[NDArray, NDArray]:
    """Uniform arc-length samples (n, 2) and unit tangents (n, 2) of a polyline, optionally smoothed."""
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) < 2:
        raise ExtractionError("the centreline could not be followed (fewer than 2 points)")
    s = _arc(points)
    keep = np.r_[True, np.diff(s) > 1e-9]
    points, s = points[keep], s[keep]
    if len(points) < 4:
        n = max(2, int(np.ceil(s[-1] / step)) + 1)
        su = np.linspace(0, s[-1], n)
        q = np.stack([np.interp(su, s, points[:, 0]), np.interp(su, s, points[:, 1])], 1)
    else:
        tck, _ = interpolate.splprep(points.T, u=s / s[-1], s=smooth * len(points), k=3)
        dense = np.stack(interpolate.splev(np.linspace(0, 1, max(200, 4 * len(points))), tck), 1)
        sd = _arc(dense)
        su = np.linspace(0, sd[-1], max(2, int(round(sd[-1] / step)) + 1))
        q = np.stack([np.interp(su, sd, dense[:, 0]), np.interp(su, sd, dense[:, 1])], 1)
    t = np.gradient(q, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    return q, t


def _normals(t: NDArray) -> NDArray:
    return np.stack([-t[:, 1], t[:, 0]], 1)


def _sample(feature: NDArray, points: NDArray) -> NDArray:
    return ndimage.map_coordinates(feature, [points[..., 1], points[..., 0]], order=1, mode="constant", cval=-1e9)


def _first_exit(profile: NDArray, level: float, offsets: NDArray) -> NDArray:
    """Sub-pixel distance along each row of profile (n, k) to the first fall below level; NaN if none."""
    below = profile <= level
    k = np.argmax(below, axis=1)
    ok = below[np.arange(len(k)), k] & (k > 0) & (profile[:, 0] > level)
    k = np.clip(k, 1, profile.shape[1] - 1)
    rows = np.arange(len(k))
    f0, f1 = profile[rows, k - 1], profile[rows, k]
    frac = np.clip((f0 - level) / np.maximum(f0 - f1, 1e-12), 0, 1)
    out = offsets[k - 1] + frac * (offsets[k] - offsets[k - 1])
    return np.where(ok, out, np.nan)


def _edges(feature, level, q, t, reach, linear=None):
    """Distances (n,), (n,) from centreline samples to the body edge along +normal and -normal.

    With `linear` (a feature linear in the body's area coverage, body 1, background 0), each crossing is
    re-found at the local half level of that feature (``_local_half_crossing``)."""
    nrm = _normals(t)
    off = np.arange(0.0, reach, PROFILE_STEP_PX)
    plus = _sample(feature, q[:, None, :] + off[None, :, None] * nrm[:, None, :])
    minus = _sample(feature, q[:, None, :] - off[None, :, None] * nrm[:, None, :])
    a, b = _first_exit(plus, level, off), _first_exit(minus, level, off)
    if linear is not None:
        a = _local_half_crossing(linear, q, nrm, a)
        b = _local_half_crossing(linear, q, -nrm, b)
    return a, b, nrm


def _local_half_crossing(linear: NDArray, q: NDArray, direction: NDArray, distance: NDArray) -> NDArray:
    """Sub-pixel edge distances (n,) along `direction` (n, 2) from q (n, 2), re-found near `distance` (n,)
    where the profile of `linear` crosses half-way between its own body level (EDGE_SIDE_PX inside) and
    background level (EDGE_SIDE_PX outside). The photo is a coverage-weighted mix of body and background
    colour, blurred: on a straight edge its half level lies on the edge whatever the local shading or
    shadow, which a single global level of a non-linear feature (chroma) does not. Crossings without
    contrast, or moved by more than EDGE_SIDE_PX / 2, keep their first value."""
    d0 = np.nan_to_num(distance)
    u = np.arange(-EDGE_SIDE_PX, EDGE_SIDE_PX + 1e-9, EDGE_STEP_PX)
    pts = q[:, None, :] + (d0[:, None] + u[None, :])[..., None] * direction[:, None, :]
    prof = ndimage.map_coordinates(linear, [pts[..., 1], pts[..., 0]], order=1, mode="nearest")  # (n, k)
    side = max(2, int(round(EDGE_SIDE_WIDTH_PX / EDGE_STEP_PX)))
    inside = prof[:, :side].mean(axis=1)
    outside = prof[:, -side:].mean(axis=1)
    half = 0.5 * (inside + outside)
    contrast = inside - outside
    centre = len(u) // 2
    # the crossing next to the first estimate: outwards from it if it is still above half, else inwards
    above = prof > half[:, None]
    rows = np.arange(len(q))
    out_k = centre + np.argmax(~above[:, centre:], axis=1)  # first sample at or below half, outwards
    in_k = centre - np.argmax(above[:, centre::-1], axis=1)  # first sample above half, inwards
    k = np.where(~above[rows, centre], in_k + 1, out_k)
    k = np.clip(k, 1, len(u) - 1)
    f0, f1 = prof[rows, k - 1], prof[rows, k]
    frac = np.clip((f0 - half) / np.where(np.abs(f0 - f1) > 1e-9, f0 - f1, 1e-9), 0, 1)
    refined = d0 + u[k - 1] + frac * EDGE_STEP_PX
    ok = (np.isfinite(distance) & (contrast > 0.3) & (prof[rows, k - 1] > half) & (prof[rows, k] <= half)
          & (np.abs(refined - d0) < 0.5 * EDGE_SIDE_PX))
    return np.where(ok, refined, distance)


def _ray(feature, level, start, direction, reach):
    off = np.arange(0.0, reach, PROFILE_STEP_PX)
    prof = _sample(feature, start[None, None, :] + off[None, :, None] * direction[None, None, :])
    return float(_first_exit(prof, level, off)[0])


def _pleat_side(a: NDArray, b: NDArray, window: int) -> int:
    """+1 if the +normal side is pleated, -1 if the -normal side is, 0 if neither (edge roughness)."""
    def roughness(x):
        x = x[np.isfinite(x)]
        w = max(5, window // 2)  # half a thickness of arc: holds a gap between two pleats
        if len(x) < 2 * w:
            return 0.0
        return float(np.median(ndimage.maximum_filter1d(x, w) - ndimage.minimum_filter1d(x, w)))
    ra, rb = roughness(a), roughness(b)
    threshold = max(3.0, 0.1 * np.nanmedian(a + b))
    if ra > threshold and ra > 3 * rb:
        return 1
    if rb > threshold and rb > 3 * ra:
        return -1
    return 0


def _envelope(x: NDArray, window: int) -> NDArray:
    """Lower envelope of an edge distance: the valleys between pleats (rolling minimum, then smoothed)."""
    good = np.isfinite(x)
    end = max(2, window // 3)  # samples next to an end face cross the face, not the pleats
    good[:end] = False
    good[len(x) - end:] = False
    if good.sum() < 2:
        good = np.isfinite(x)
    filled = np.interp(np.arange(len(x)), np.flatnonzero(good), x[good])
    low = ndimage.minimum_filter1d(filled, window, mode="nearest")
    return ndimage.uniform_filter1d(low, window, mode="nearest")


def _edge_alignment(gradient, points: NDArray, nrm: NDArray) -> NDArray:
    """|cos| of the angle between the feature gradient at edge points and the normals (1: a long side)."""
    gx, gy = gradient
    pts = np.nan_to_num(points)
    g = np.stack([ndimage.map_coordinates(c, [pts[:, 1], pts[:, 0]], order=1, mode="nearest") for c in (gx, gy)], 1)
    return np.abs(np.einsum("ij,ij->i", _unit(g), nrm))


def _recentre(feature, level, q, t, reach, pleated, smooth, gradient=None):
    a, b, nrm = _edges(feature, level, q, t, reach)
    if gradient is not None:
        # a crossing on an end face (its edge runs across the normal) is no cross-section of the body
        side_plus = _edge_alignment(gradient, q + a[:, None] * nrm, nrm) > 0.9
        side_minus = _edge_alignment(gradient, q - b[:, None] * nrm, nrm) > 0.9
    else:
        side_plus = side_minus = np.ones(len(q), bool)
    thickness = a + b
    window = max(5, int(round(np.nanmedian(thickness) / COARSE_STEP_PX)))
    if pleated is None:
        pleated = _pleat_side(a, b, window)
    if pleated == 1:
        a = _envelope(a, window)
    elif pleated == -1:
        b = _envelope(b, window)
    ok = np.isfinite(a) & np.isfinite(b)
    if pleated != 1:
        ok &= side_plus
    if pleated != -1:
        ok &= side_minus
    if ok.sum() < 4:
        return q, t, a + b, pleated
    # a cross-section much thinner or thicker than its neighbours runs along an end face (or into the
    # clamp's shadow): leave such samples out rather than move them
    local = ndimage.median_filter(np.where(ok, a + b, np.nanmedian(a + b)), size=2 * window + 1, mode="nearest")
    ok &= np.abs(a + b - local) < 0.08 * local
    ok &= np.abs(a - b) < 0.5 * local  # a move of more than a quarter thickness is an end-face artefact
    s = _arc(q)
    margin = 2.0 + 0.05 * float(np.nanmedian(local))
    ok &= (s > margin) & (s < s[-1] - margin)  # samples on an end face have no cross-section
    if ok.sum() < 4:
        return q, t, a + b, pleated
    centre = q + (0.5 * (a - b))[:, None] * nrm
    q2, t2 = _resample(centre[ok], COARSE_STEP_PX, smooth)
    return q2, t2, (a + b)[ok], pleated


def _unit(v: NDArray) -> NDArray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _extend_to_face(feature, level, q, span, reach, thickness, curvature=1.0, check=True, pleated=0):
    """Points beyond q[-1] along a circular arc (tangent and curvature of a quadratic fit over the last
    `span` px, curvature limited to 1/thickness) up to the body edge."""
    s = _arc(q[::-1])
    sel = s <= max(span, 3.0)
    if sel.sum() < 4:
        t0, kappa = _unit(q[-1] - q[-2]), 0.0
    else:
        c = np.polyfit(-s[sel], q[::-1][sel], 2)  # r(u), u = arc beyond the last point
        d1, d2 = c[1], 2 * c[0]
        t0 = _unit(d1)
        kappa = float((d1[0] * d2[1] - d1[1] * d2[0]) / max(np.linalg.norm(d1) ** 3, 1e-12))
        kappa = float(np.clip(kappa, -1.0 / thickness, 1.0 / thickness)) * curvature
    n0 = np.array([-t0[1], t0[0]])
    u = np.arange(PROFILE_STEP_PX, reach, PROFILE_STEP_PX)
    if abs(kappa) < 1e-9:
        along, across = u, 0.0 * u
    else:
        along, across = np.sin(kappa * u) / kappa, (1 - np.cos(kappa * u)) / kappa
    pts = q[-1] + along[:, None] * t0 + across[:, None] * n0
    prof = _sample(feature, pts)
    below = np.flatnonzero(prof <= level)
    if len(below) and below[0] == 0:
        return pts[:0], True
    if len(below):
        k = below[0]
        f0, f1 = prof[k - 1], prof[k]
        frac = np.clip((f0 - level) / max(f0 - f1, 1e-12), 0, 1)
        end = pts[k - 1] + frac * (pts[k] - pts[k - 1])
    else:  # the face is further than `reach` (a slender body): grow by the whole arc, not done yet
        k, end = len(pts) + 1, None
    # keep the extension only while it stays near the middle of the body (a wrong tangent runs into a side)
    keep = pts[0:k - 1:3]
    if len(keep) and check:
        angle = np.arctan2(t0[1], t0[0]) + kappa * u[0:k - 1:3]
        tangents = np.stack([np.cos(angle), np.sin(angle)], 1)
        a, b, _ = _edges(feature, level, keep, tangents, reach)
        if pleated == 1:  # only the smooth side tells where the middle is
            off = ~(np.abs(b - 0.5 * thickness) <= 0.1 * thickness)
        elif pleated == -1:
            off = ~(np.abs(a - 0.5 * thickness) <= 0.1 * thickness)
        else:
            off = ~(np.abs(a - b) <= 0.2 * thickness)
        if off.any():
            first = int(np.argmax(off))
            if first - 2 < 0.15 * thickness / (3 * PROFILE_STEP_PX):
                # stuck (the end is off-centre): step a little anyway and let the re-centring correct it
                first = int(np.ceil(0.15 * thickness / (3 * PROFILE_STEP_PX))) + 2
            return keep[:max(first - 2, 0)], False
    if end is None:
        return keep, False
    return np.concatenate([keep, end[None]]), True


def _face_end(feature, gradient, level, q, reach, thickness, pleated=0):
    """Points from q[-1] to the middle of the end face, joined by a cubic that leaves q[-1] along the
    centreline and meets the face along its normal. None if no flat face is found.

    The face is found from the ray along the last tangent: at its hit point the feature gradient gives
    the face normal; walking along the face (2 px inside) to where the body ends on either side gives
    its two corners, and the end point is their midpoint.
    """
    t0 = _unit(q[-1] - q[max(0, len(q) - 6)])
    d = _ray(feature, level, q[-1], t0, reach)
    if not np.isfinite(d):
        return None
    hit = q[-1] + d * t0
    gx, gy = gradient
    g = _unit(np.array([ndimage.map_coordinates(c, [[hit[1]], [hit[0]]], order=1)[0] for c in (gx, gy)]))
    if float(g @ -t0) < 0.5:  # the ray met a long side, not an end face
        return None
    along = np.array([-g[1], g[0]])
    u = np.arange(0.0, 1.5 * thickness, PROFILE_STEP_PX)

    def extents(origin, direction_in, along_dir):
        # the face's two ends, measured on lines 3..9 px inside the face (median over the depths)
        depths = np.arange(3.0, 10.0, 1.5)
        probes = (origin[None, None] + depths[:, None, None] * direction_in[None, None]
                  + u[None, :, None] * along_dir[None, None])
        plus = _first_exit(_sample(feature, probes), level, u)
        probes = (origin[None, None] + depths[:, None, None] * direction_in[None, None]
                  - u[None, :, None] * along_dir[None, None])
        minus = _first_exit(_sample(feature, probes), level, u)
        def median(x):
            return float(np.median(x[np.isfinite(x)])) if np.isfinite(x).any() else np.nan
        return median(plus), median(minus)

    e_plus, e_minus = extents(hit, g, along)
    # +along is about -normal of the centreline, so a pleated +normal side (pleated = 1) is at -along
    if pleated == 1 and np.isfinite(e_plus):
        return hit + (e_plus - 0.5 * thickness) * along
    if pleated == -1 and np.isfinite(e_minus):
        return hit - (e_minus - 0.5 * thickness) * along
    if not (np.isfinite(e_plus) and np.isfinite(e_minus)) or not 0.5 * thickness < e_plus + e_minus < 1.5 * thickness:
        return None
    # the face normal again from the face's end points (the gradient at one point is noisy), then re-measure
    corner_plus = hit + e_plus * along
    corner_minus = hit - e_minus * along
    along = _unit(corner_plus - corner_minus)
    g = np.array([along[1], -along[0]])
    if float(g @ t0) > 0:
        g = -g
    centre = 0.5 * (corner_plus + corner_minus)
    e_plus, e_minus = extents(centre, g, along)
    if not (np.isfinite(e_plus) and np.isfinite(e_minus)):
        return None
    end = centre + 0.5 * (e_plus - e_minus) * along
    if float(np.linalg.norm(end - q[-1])) > 1.0 * thickness:
        return None
    return end


def _end_fit(q: NDArray, end: NDArray | None, span: float) -> NDArray:
    """Replace the last `span` px of q by a least-squares quadratic through them and the face middle `end`
    (weighted 10x), so the centreline ends on the middle of the end face without a kink."""
    if end is None:
        return q
    s = _arc(q[::-1])
    sel = s <= span
    if sel.sum() < 4:
        return np.concatenate([q, end[None]])
    local = q[::-1][sel][::-1]
    pts = np.concatenate([local, end[None]])
    u = _arc(pts)
    w = np.ones(len(pts))
    w[-1] = 10.0
    w[0] = 10.0  # keep the join with the rest of the line
    cx = np.polyfit(u, pts[:, 0], 2, w=w)
    cy = np.polyfit(u, pts[:, 1], 2, w=w)
    uu = np.arange(0.0, u[-1] + 1e-9, COARSE_STEP_PX)
    uu[-1] = u[-1]
    fit = np.stack([np.polyval(cx, uu), np.polyval(cy, uu)], 1)
    fit[-1] = end
    return np.concatenate([q[: len(q) - int(sel.sum())], fit])


@dataclass
class _Found:
    centreline: NDArray  # (n, 2) px, ordered, end faces included
    thickness: NDArray  # (n,) px
    outline: NDArray
    pleated: int
    mask: NDArray


def find_centreline(feature: NDArray, level: float, mask: NDArray, path: Path, start_near: NDArray | None = None,
                    pleated: int | None = None, linear: NDArray | None = None) -> _Found:
    """Ordered centreline (fixed end first if start_near is given), thickness and outline of one body."""
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, 5)
    half = float(dist.max())
    reach = 2.5 * half + 10
    factor = max(1, int(half // 16))
    small = cv2.resize(mask, (mask.shape[1] // factor, mask.shape[0] // factor), interpolation=cv2.INTER_AREA) > 127
    skel = _longest_path(_thin(small))
    if len(skel) < 3:
        raise ExtractionError(f"{path}: the body is too small or round to have a centreline; check the photo")
    path_px = skel * factor + (factor - 1) / 2.0
    # drop the skeleton's spurs into the corners at both ends
    s = _arc(path_px)
    d = dist[np.clip(path_px[:, 1].round().astype(int), 0, mask.shape[0] - 1),
             np.clip(path_px[:, 0].round().astype(int), 0, mask.shape[1] - 1)]
    def end_half(sel):
        vals = d[sel]
        return float(np.median(vals)) if len(vals) else half
    h0 = end_half((s > half) & (s < 3 * half))
    h1 = end_half((s[-1] - s > half) & (s[-1] - s < 3 * half))
    # the middle of the longest path is on the medial axis whatever the spurs do
    keep = (s > max(1.5 * h0, 0.25 * s[-1])) & (s < s[-1] - max(1.5 * h1, 0.25 * s[-1]))
    if keep.sum() < 4:
        keep = (s > 0.3 * s[-1]) & (s < 0.7 * s[-1])
    core = path_px[keep]
    if start_near is not None and np.linalg.norm(core[-1] - start_near) < np.linalg.norm(core[0] - start_near):
        core = core[::-1]
    q, t = _resample(core, COARSE_STEP_PX, smooth=4.0)
    gradient = (cv2.Sobel(feature, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(feature, cv2.CV_32F, 0, 1, ksize=3))
    detect = pleated is None  # look for a pleated side until one is seen (a short core may not show it)
    q, t, thick, pleated = _recentre(feature, level, q, t, reach, pleated, smooth=2.0, gradient=gradient)
    # grow to the end faces: extend along an arc fitted to the last stretch, re-centre, repeat
    # (the corners of an end face are blurred, so the last pixels before a face are never re-centred)
    done = [False, False]
    for iteration in range(25):
        h_all = float(np.nanmedian(thick))
        h_end = [float(np.nanmedian(thick[:10])), float(np.nanmedian(thick[-10:]))]
        h_end = [h if np.isfinite(h) else h_all for h in h_end]
        curvature = 0.0 if iteration < 2 else 1.0
        head, done[0] = _extend_to_face(feature, level, q[::-1], 0.8 * h_end[0], reach, h_end[0], curvature,
                                        pleated=-(pleated or 0))
        tail, done[1] = _extend_to_face(feature, level, q, 0.8 * h_end[1], reach, h_end[1], curvature,
                                        pleated=pleated or 0)
        previous_ends = q[[0, -1]].copy()
        smooth = 1.0 if iteration < 2 else 0.2
        q, t = _resample(np.concatenate([head[::-1].reshape(-1, 2), q, tail.reshape(-1, 2)]), COARSE_STEP_PX,
                         smooth=smooth)
        q, t, thick, pleated = _recentre(feature, level, q, t, reach, None if detect and not pleated else pleated,
                                         smooth=smooth, gradient=gradient)
        if iteration >= 3 and (all(done) or np.abs(q[[0, -1]] - previous_ends).max() < 0.5):
            break  # both ends reached their faces, or the ends no longer move
    h_end = [float(np.nanmedian(thick[:10])), float(np.nanmedian(thick[-10:]))]
    h_end = [h if np.isfinite(h) else float(np.nanmedian(thick)) for h in h_end]
    q = _end_fit(q[::-1], _face_end(feature, gradient, level, q[::-1], reach, h_end[0], -pleated),
                 0.6 * h_end[0])[::-1]
    q = _end_fit(q, _face_end(feature, gradient, level, q, reach, h_end[1], pleated), 0.6 * h_end[1])
    head, _ = _extend_to_face(feature, level, q[::-1], 0.8 * h_end[0], reach, h_end[0], check=False)
    tail, _ = _extend_to_face(feature, level, q, 0.8 * h_end[1], reach, h_end[1], check=False)
    line = np.concatenate([head[::-1].reshape(-1, 2), q, tail.reshape(-1, 2)])
    dense, dense_t = _resample(line, DENSE_STEP_PX, smooth=0.0)
    # the thickness from crossings at the local half level of a colour-linear feature (the centreline is
    # not re-centred on them: its end-node directions came out no better, at t = 0 on the PneuNet worse)
    a, b, _ = _edges(feature, level, dense, dense_t, reach, linear)
    window = max(5, int(round(np.nanmedian(a + b) / DENSE_STEP_PX)))
    if pleated == 1:
        a = _envelope(a, window)
    elif pleated == -1:
        b = _envelope(b, window)
    margin = int(round(2.0 + 0.05 * float(np.nanmedian(a + b))))
    ok = np.ones(len(a), bool)
    if pleated != 1:
        ok &= _edge_alignment(gradient, dense + np.nan_to_num(a)[:, None] * _normals(dense_t), _normals(dense_t)) > 0.9
    if pleated != -1:
        ok &= _edge_alignment(gradient, dense - np.nan_to_num(b)[:, None] * _normals(dense_t), _normals(dense_t)) > 0.9
    thickness = _smooth_profile(np.where(ok, a + b, np.nan), window, margin)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outline = max(contours, key=len).reshape(-1, 2).astype(float)
    return _Found(dense, thickness, outline, pleated, mask)


def _smooth_profile(x: NDArray, window: int, margin: int) -> NDArray:
    """Fill gaps and smooth a thickness profile (local quadratic fits); the `margin` samples at each end
    face have no cross-section and are extrapolated from their neighbours."""
    n = len(x)
    valid = np.isfinite(x)
    good = valid.copy()
    good[:margin] = False
    good[n - margin:] = False
    local = ndimage.median_filter(np.where(valid, x, 0.0), size=window, mode="nearest")
    good &= np.abs(np.where(valid, x, 0.0) - local) < 0.08 * np.maximum(local, 1e-9)
    if good.sum() < 8:
        good = valid
    idx = np.flatnonzero(good)
    filled = np.interp(np.arange(n), idx, x[good])
    span = max(5, (window // 2) | 1)
    smooth = savgol_filter(filled, min(span, (n - 1) | 1 if n % 2 == 0 else n), 2, mode="interp") if n > 5 else filled
    # linear extrapolation over the end margins, from the fitted profile next to them
    for lo, hi, sl in ((idx[0], min(idx[0] + span, n), slice(0, idx[0])), (max(idx[-1] - span, 0), idx[-1] + 1,
                                                                            slice(idx[-1] + 1, n))):
        if sl.stop > sl.start and hi - lo >= 3:
            c = np.polyfit(np.arange(lo, hi), smooth[lo:hi], 1)
            smooth[sl] = np.polyval(c, np.arange(n)[sl])
    return smooth


# --- scale and markers -----------------------------------------------------------------------------
def aruco_scale(img: NDArray, marker_size_m: float) -> float | None:
    """px per m from the side length of the first ArUco DICT_4X4_50 marker found, or None.

    The detector's corners lie on the pixel boundary of its thresholded contour (up to half a pixel
    inside the printed square, 1-2% of a 50 px marker); the four outer edges are therefore re-found at
    sub-pixel precision (``_refine_square``) and the side is the mean distance between their corners.
    """
    aruco = cv2.aruco
    dictionary = aruco.getPredefinedDictionary(getattr(aruco, ARUCO_DICTIONARY))
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    detector = aruco.ArucoDetector(dictionary, aruco.DetectorParameters())
    # sensor noise breaks the marker's outline in the adaptive threshold now and then (2 in 12 rendered
    # photos of a 64 px marker); a lightly smoothed copy finds it then
    for candidate in (gray, cv2.GaussianBlur(gray, (0, 0), 1.0), cv2.medianBlur(gray, 3)):
        corners, ids, _ = detector.detectMarkers(candidate)
        if ids is not None and len(ids):
            break
    else:
        return None
    c = _refine_square(gray.astype(np.float32), corners[0].reshape(4, 2).astype(float))
    sides = np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)
    return float(sides.mean() / marker_size_m)


def _refine_square(gray: NDArray, corners: NDArray, passes: int = 3) -> NDArray:
    """Sub-pixel corners (4, 2) of a dark printed square on a light margin, from its four edges.

    Along each side (its middle 70%, 1 px apart) the grey profile across the edge crosses half-way
    between the dark inside and the light outside; a straight line fitted to these crossings is the
    edge, and adjacent edges meet at the corners. The profile reaches 0.7 module (1/6 side) each way,
    so it stays on the black border inside and on the quiet zone outside.
    """
    c = np.asarray(corners, float)
    for _ in range(passes):
        side = float(np.mean(np.linalg.norm(c - np.roll(c, -1, axis=0), axis=1)))
        reach = float(np.clip(0.7 * side / 6, 1.5, 8.0))
        offsets = np.arange(-reach, reach + 1e-9, 0.25)
        centre = c.mean(axis=0)
        lines = []
        for k in range(4):
            a, b = c[k], c[(k + 1) % 4]
            d = _unit(b - a)
            n = np.array([-d[1], d[0]])
            if float(n @ (0.5 * (a + b) - centre)) < 0:
                n = -n  # outward
            length = float(np.linalg.norm(b - a))
            along = np.arange(0.15 * length, 0.85 * length, 1.0)
            pts = a + along[:, None] * d  # (m, 2)
            prof = _sample(gray, pts[:, None, :] + offsets[None, :, None] * n[None, None, :])  # (m, k)
            level = 0.5 * (prof[:, :3].mean(axis=1) + prof[:, -3:].mean(axis=1))
            # first rise above the local half level from the dark side (the crossing is "exit from dark")
            t = _first_exit(-(prof - level[:, None]) + 0.0, 0.0, offsets)
            ok = np.isfinite(t) & (prof[:, -3:].mean(axis=1) - prof[:, :3].mean(axis=1) > 20)
            if ok.sum() < 3:
                return c
            edge = pts[ok] + t[ok, None] * n
            mid = edge.mean(axis=0)
            _, _, vt = np.linalg.svd(edge - mid)
            lines.append((mid, vt[0]))
        new = []
        for k in range(4):  # corner k is where edge k-1 (into it) meets edge k (out of it)
            (p1, d1), (p2, d2) = lines[k - 1], lines[k]
            m = np.array([d1, -d2]).T
            if abs(np.linalg.det(m)) < 1e-6:
                return c
            u = np.linalg.solve(m, p2 - p1)
            new.append(p1 + u[0] * d1)
        c = np.array(new)
    return c


def _read_markers(folder: Path) -> NDArray:
    table = folder / "markers.csv"
    if not table.is_file():
        raise ExtractionError(f"{folder}: marker mode needs markers.csv with an x1 column (m along the rest body), "
                              "one row per dot")
    try:
        with open(table, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh))
        x1 = np.sort(np.array([float(r["x1"]) for r in rows]))
    except (OSError, UnicodeDecodeError, csv.Error, KeyError, TypeError, ValueError):
        raise ExtractionError(f"{table}: needs a numeric x1 column (m), one row per dot") from None
    return x1


def _marker_arcs(img: NDArray, found: _Found, n_markers: int, path: Path) -> NDArray:
    """Arc lengths (px) along the centreline of coloured dots inside the body (hue unlike the body's)."""
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV).astype(np.float32)
    inside = cv2.erode(found.mask, np.ones((3, 3), np.uint8)) > 0
    hue = hsv[..., 0]
    body_hue = np.median(hue[inside])
    dh = np.abs(hue - body_hue)
    dh = np.minimum(dh, 180 - dh)
    dots = (inside & (dh > 25) & (hsv[..., 1] > 60)).astype(np.uint8)
    n, _, stats, centroids = cv2.connectedComponentsWithStats(dots, connectivity=8)
    big = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= 6) + 1
    if len(big) != n_markers:
        raise ExtractionError(f"{path}: found {len(big)} marker dots, markers.csv lists {n_markers}; "
                              "make every dot visible or fix markers.csv")
    tree = cKDTree(found.centreline)
    _, k = tree.query(centroids[big])
    return np.sort(_arc(found.centreline)[k])


# --- material coordinates --------------------------------------------------------------------------
def _x1_map(arc: NDArray, thickness: NDArray, rest_x1: NDArray | None, rest_h: NDArray | None, length_m: float,
            stretch: str) -> NDArray:
    """Material x1 (m) of centreline samples: uniform in arc length, or stretch = thickness ratio."""
    x1 = arc / arc[-1] * length_m
    if stretch == "uniform" or rest_x1 is None:
        return x1
    ds = np.diff(arc)
    h_mid = 0.5 * (thickness[1:] + thickness[:-1])
    for _ in range(6):  # fixed point of dx1/ds = h_rest(x1) / h(s)
        hr = np.interp(0.5 * (x1[1:] + x1[:-1]), rest_x1, rest_h)
        x1 = np.r_[0.0, np.cumsum(ds * hr / h_mid)]
        x1 *= length_m / x1[-1]
    return x1


def _sample_body(mask: NDArray, target: int) -> NDArray:
    area = int(np.count_nonzero(mask))
    stride = max(1, int(np.sqrt(area / max(target, 1))))
    off = stride // 2
    vs, us = np.nonzero(mask[off::stride, off::stride])
    return np.stack([us * stride + off, vs * stride + off], 1).astype(float)


def _material_points(found: _Found, x1_line: NDArray, to_world, height_m: float, length_m: float,
                     target: int) -> tuple[NDArray, NDArray, NDArray]:
    """(x1, x2), (X, Y) and weights of sampled body pixels, x2 = normal offset * H / local thickness.

    The pixels are a regular grid in the photo, so a bent body is sampled more densely in material
    coordinates on its inner side (the outer side is stretched by 1 + kappa * offset). Each point's
    weight is the material area it stands for, 1 / det(dX/dx) = (dx1/ds) (H/h) / (1 - kappa * offset),
    so the fit sees the material evenly. Unweighted, the uneven sampling tilts the end nodes' r_x by
    0.8-1.2 degrees at t = 10 ms on the quarter circle (0.2-0.45 degrees weighted)."""
    px = _sample_body(found.mask, target)
    line_w = to_world(found.centreline)
    t = np.gradient(line_w, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    n = _normals(t)
    pts_w = to_world(px)
    _, k = cKDTree(line_w).query(pts_w)
    rel = pts_w - line_w[k]
    along = np.einsum("ij,ij->i", rel, t[k])
    offset = np.einsum("ij,ij->i", rel, n[k])
    arc_w = _arc(line_w)
    s = arc_w[k] + along
    x1 = np.interp(s, arc_w, x1_line, left=-1.0, right=-1.0)
    thickness_w = np.interp(s, arc_w, found.thickness) * (arc_w[-1] / max(_arc(found.centreline)[-1], 1e-12))
    x2 = offset * height_m / thickness_w
    keep = (s >= 0) & (s <= arc_w[-1]) & (np.abs(x2) <= height_m / 2) & (x1 >= 0) & (x1 <= length_m)
    ds = np.maximum(np.gradient(arc_w), 1e-12)
    angle = np.unwrap(np.arctan2(t[:, 1], t[:, 0]))
    # curvature (1/m, positive towards +normal), smoothed over 15 px so pixel noise does not enter
    kappa = ndimage.uniform_filter1d(np.gradient(angle) / ds, 15, mode="nearest")
    stretch = np.gradient(x1_line) / ds  # dx1/ds
    jacobian = np.clip(1.0 - kappa[k] * offset, 0.2, None) * (thickness_w / height_m) / np.maximum(stretch[k], 1e-12)
    return np.stack([x1[keep], x2[keep]], 1), pts_w[keep], 1.0 / jacobian[keep]


# --- the folder ------------------------------------------------------------------------------------
def _end_side(p_fixed: NDArray, p_free: NDArray) -> str:
    d = p_free - p_fixed
    if abs(d[0]) >= abs(d[1]):
        return "left" if d[0] > 0 else "right"
    return "top" if d[1] > 0 else "bottom"


def _choose_fixed_end(first: _Found, others: list[_Found], gray: NDArray, path: Path) -> bool:
    """True if the rest centreline must be reversed so that it starts at the fixed end.

    The fixed end is the end that stays put over the frames; with one frame (or no motion), the end
    next to the darker surroundings (the clamp).
    """
    a, b = first.centreline[0], first.centreline[-1]
    if others:
        ends = np.array([[f.centreline[0], f.centreline[-1]] for f in others])  # (k, 2, 2)
        moved_a = np.median(np.min(np.linalg.norm(ends - a, axis=2), axis=1))
        moved_b = np.median(np.min(np.linalg.norm(ends - b, axis=2), axis=1))
        if max(moved_a, moved_b) > 2.0 and min(moved_a, moved_b) < 0.5 * max(moved_a, moved_b):
            return bool(moved_b < moved_a)
    # one frame, or nothing moved: the fixed end is the one next to the dark clamp
    h = float(np.median(first.thickness))

    def darkness(p, outward):
        probe = p + outward * (0.25 * h + 3) + np.linspace(-0.4 * h, 0.4 * h, 15)[:, None] * _normals(outward[None])[0]
        return float(np.mean(ndimage.map_coordinates(gray, [probe[:, 1], probe[:, 0]], order=1, mode="nearest")))

    t = first.centreline[-1] - first.centreline[-2]
    t0 = first.centreline[1] - first.centreline[0]
    da = darkness(a, -t0 / np.linalg.norm(t0))
    db = darkness(b, t / np.linalg.norm(t))
    if abs(da - db) < 20:
        raise ExtractionError(f"{path}: cannot tell which end is fixed (no clamp seen and no end stays put); "
                              "give --fixed-end left|right|top|bottom")
    return bool(db < da)


def extract_folder(folder: Path, options: ExtractOptions = ExtractOptions(),
                   recorder: Recorder = NULL_RECORDER) -> Extraction:
    """All photos of a folder -> one PointCloud in the world frame of the rest (first) photo."""
    folder = Path(folder)
    if options.fixed_end == "auto":
        options = replace(options, fixed_end=None)
    if options.fixed_end is not None and options.fixed_end not in FIXED_ENDS:
        raise ExtractionError(f"fixed end {options.fixed_end!r} unknown; use one of {', '.join(FIXED_ENDS)}")
    if options.stretch not in STRETCH_MODELS:
        raise ExtractionError(f"stretch model {options.stretch!r} unknown; use one of {', '.join(STRETCH_MODELS)}")
    for name in ("scale_px_per_m", "marker_size_m", "length_m"):
        value = getattr(options, name)
        if value is not None and not (np.isfinite(value) and value > 0):
            raise ExtractionError(f"{name.replace('_', ' ')} must be a positive number, got {value}")
    with recorder.stage("extract"):
        images, times, times_given = list_frames(folder)
        first_path = images[0]
        if options.scale_px_per_m is None and options.marker_size_m is None and options.length_m is None:
            raise ExtractionError(f"{folder}: no scale given; give --scale PX_PER_M, --marker-size M "
                                  f"(an ArUco {ARUCO_DICTIONARY} marker in view) or --length L (m, rest length)")
        pictures = []
        for path in images:
            img = read_image(path)
            if pictures and img.shape != pictures[0].shape:
                raise ExtractionError(f"{path}: image size {img.shape[1]}x{img.shape[0]} differs from "
                                      f"{first_path.name} ({pictures[0].shape[1]}x{pictures[0].shape[0]}); "
                                      "the camera must be fixed: use photos of one size")
            pictures.append(img)
        segmenter = Segmenter(pictures[0], first_path, options.color_range)
        found: list[_Found] = []
        features = []
        for k, (path, img) in enumerate(zip(images, pictures)):
            feat = segmenter.feature(img)
            mask = body_mask(feat, segmenter.level, path)
            start = found[0].centreline[0] if found else None
            found.append(find_centreline(feat, segmenter.edge_level, mask, path, start_near=start,
                                         pleated=found[0].pleated if found and found[0].pleated else None,
                                         linear=segmenter.linear(img, mask)))
            features.append(feat)
            if k == 0:
                gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)
                if options.fixed_end is not None:
                    a, b = found[0].centreline[0], found[0].centreline[-1]
                    axis, sign = {"left": (0, 1), "right": (0, -1), "top": (1, 1), "bottom": (1, -1)}[options.fixed_end]
                    if sign * (b[axis] - a[axis]) < 0:
                        found[0] = _reverse(found[0])
        if options.fixed_end is None:
            if _choose_fixed_end(found[0], found[1:], gray, first_path):
                found[0] = _reverse(found[0])
            # order every other frame from the end nearest the rest fixed end
            root = found[0].centreline[0]
            found = [found[0]] + [f if np.linalg.norm(f.centreline[0] - root) <= np.linalg.norm(f.centreline[-1] - root)
                                  else _reverse(f) for f in found[1:]]
        rest = found[0]
        rest_arc = _arc(rest.centreline)
        # scale
        px_per_m = options.scale_px_per_m
        if px_per_m is None and options.marker_size_m is not None:
            for img in pictures:
                px_per_m = aruco_scale(img, options.marker_size_m)
                if px_per_m is not None:
                    break
            if px_per_m is None:
                raise ExtractionError(f"{first_path}: no ArUco {ARUCO_DICTIONARY} marker found in any photo; "
                                      "put one flat in view or give --scale")
        if px_per_m is None:
            chord = np.linalg.norm(rest.centreline[-1] - rest.centreline[0])
            if chord < 0.98 * rest_arc[-1]:
                raise ExtractionError(f"{first_path}: --length needs the first photo to show the body straight at "
                                      f"rest (its centreline is {rest_arc[-1] / chord - 1:.1%} longer than its chord); "
                                      "give --scale or --marker-size")
            px_per_m = rest_arc[-1] / options.length_m
        length_m = float(options.length_m) if options.length_m is not None else float(rest_arc[-1] / px_per_m)
        measured = rest_arc[-1] / px_per_m
        if abs(measured - length_m) > 0.05 * length_m:
            recorder.text("extract/warning", f"{first_path.name}: measured rest length {measured:.4g} m differs from "
                          f"--length {length_m:.4g} m by more than 5%", level="warning")
        # world frame from the rest centreline
        origin = rest.centreline[0]
        chord = rest.centreline[-1] - origin
        d = np.array([chord[0], -chord[1]]) / np.linalg.norm(chord)
        ey = np.array([-d[1], d[0]])
        fixed_end = options.fixed_end or _end_side(origin, rest.centreline[-1])
        if fixed_end in ("left", "right") and ey[1] < 0:
            ey = -ey  # y up: the picture is seen mirrored when the fixed end is on the right
        axes = np.stack([d, ey])

        def to_world(px):
            px = np.asarray(px, float)
            rel = np.stack([px[..., 0] - origin[0], origin[1] - px[..., 1]], -1)
            return rel @ axes.T / px_per_m

        # rest thickness at the fixed end: a straight line through the first quarter of the rest thickness
        # profile, its offset taken as a median so a local bump (a clamp shadow, a pleat's end) does not tilt it
        first = slice(0, max(8, len(rest_arc) // 4))
        slope = float(np.polyfit(rest_arc[first], rest.thickness[first], 1)[0])
        height_px = float(np.median(rest.thickness[first] - slope * rest_arc[first]))
        height_m = height_px / px_per_m
        marker_x1 = _read_markers(folder) if options.markers else None
        if marker_x1 is not None and len(marker_x1) and not (marker_x1[0] > 0 and marker_x1[-1] < length_m):
            raise ExtractionError(f"{folder / 'markers.csv'}: x1 = {marker_x1[0]:g} .. {marker_x1[-1]:g} must lie "
                                  f"inside the body, 0 < x1 < L = {length_m:g} m (x1 in m from the fixed end)")
        frames, material, spatial, weights, frame_index = [], [], [], [], []
        rest_x1 = rest_arc / rest_arc[-1] * length_m
        for k, (path, img, f) in enumerate(zip(images, pictures, found)):
            arc = _arc(f.centreline)
            if marker_x1 is not None:
                s_m = _marker_arcs(img, f, len(marker_x1), path)
                x1_line = np.interp(arc, np.r_[0.0, s_m, arc[-1]], np.r_[0.0, marker_x1, length_m])
            else:
                x1_line = _x1_map(arc, f.thickness, None if k == 0 else rest_x1, rest.thickness, length_m,
                                  options.stretch)
            mat, spa, wts = _material_points(f, x1_line, to_world, height_m, length_m, options.points_per_frame)
            if len(mat) < 50:
                raise ExtractionError(f"{path}: only {len(mat)} body points found; check the photo")
            material.append(mat)
            spatial.append(spa)
            weights.append(wts)
            frame_index.append(np.full(len(mat), k))
            frames.append(FrameGeometry(path, f.centreline, arc, f.thickness, x1_line, f.outline, f.pleated))
            recorder.image("extract/photo", img, frame=k)
            recorder.image("extract/mask", (f.mask > 0).astype(np.uint8) * 255, frame=k)
            recorder.lines("extract/photo/outline", [f.outline], frame=k)  # pixels, over the photo
            recorder.lines("extract/photo/centreline", [f.centreline], frame=k)
            recorder.points("extract/points", spa, time_s=float(times[k]), frame=k)
            recorder.lines("extract/centreline", [to_world(f.centreline)], time_s=float(times[k]), frame=k)
            recorder.values("extract/thickness", {
                "image": path.name, "x1_m": x1_line.tolist(), "thickness_m": (f.thickness / px_per_m).tolist()},
                frame=k)
        cloud = PointCloud(times, np.concatenate(frame_index), np.concatenate(material), np.concatenate(spatial),
                           np.concatenate(weights), str(folder))
        recorder.values("extract/summary", {
            "folder": str(folder), "frames": len(images), "points": int(len(cloud.frame)), "px_per_m": px_per_m,
            "length_m": length_m, "height_m": height_m, "fixed_end": fixed_end, "feature": segmenter.name,
            "times_given": times_given, "stretch": options.stretch})
        return Extraction(cloud, length_m, height_m, images, np.asarray(times, float), times_given,
                          float(px_per_m), np.asarray(origin, float), axes, fixed_end, segmenter.name, tuple(frames))


def _reverse(f: _Found) -> _Found:
    return _Found(f.centreline[::-1].copy(), f.thickness[::-1].copy(), f.outline, -f.pleated, f.mask)


# --- overlays --------------------------------------------------------------------------------------
def write_overlays(extraction: Extraction, frames: NodalFrames, out_dir: Path) -> list[Path]:
    """One PNG per photo: outline (green), centreline (blue), nodes (red) and r_x / r_y arrows (from q)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    q = np.asarray(frames.q).reshape(frames.q.shape[0], -1, 6)
    arrow_m = frames.length_m / frames.n_elements * 0.8
    for k, (path, geo) in enumerate(zip(extraction.images, extraction.frames)):
        img = read_image(path)
        scale = max(1, int(round(max(img.shape[:2]) / 700)))
        cv2.polylines(img, [np.round(geo.outline_px).astype(np.int32)], True, (60, 200, 60), scale, cv2.LINE_AA)
        cv2.polylines(img, [np.round(geo.centreline_px).astype(np.int32)], False, (230, 120, 20), scale, cv2.LINE_AA)
        if k < len(q):
            nodes = q[k]
            pos = extraction.to_px(nodes[:, :2])
            rx = extraction.directions_to_px(nodes[:, 2:4]) * arrow_m
            ry = extraction.directions_to_px(nodes[:, 4:6]) * (frames.height_m / 2)
            for p, a, b in zip(pos, rx, ry):
                tip_x, tip_y = p + a, p + b
                cv2.arrowedLine(img, _pt(p), _pt(tip_x), (40, 40, 230), scale, cv2.LINE_AA, tipLength=0.2)
                cv2.arrowedLine(img, _pt(p), _pt(tip_y), (200, 40, 200), scale, cv2.LINE_AA, tipLength=0.2)
                cv2.circle(img, _pt(p), 3 * scale, (0, 0, 200), -1, cv2.LINE_AA)
        cv2.putText(img, f"{path.name}  t = {extraction.times_s[k]:.4g} s  red r_x, magenta r_y", (8, 18),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45 * scale, (20, 20, 20), scale, cv2.LINE_AA)
        target = out_dir / f"overlay_{path.stem}.png"
        ok, buf = cv2.imencode(".png", img)
        if not ok:
            raise ExtractionError(f"{target}: could not encode the overlay")
        written.append(atomic.write_bytes(target, buf.tobytes()))
    return written


def _pt(p: NDArray) -> tuple[int, int]:
    return int(round(float(p[0]))), int(round(float(p[1])))
