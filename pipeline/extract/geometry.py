"""Polylines and image sampling in pixel coordinates (u, v), v down: arc length, resampling, normals."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import interpolate, ndimage

from .options import ExtractionError

#: Value of a feature sampled outside the image: below every level, so a profile leaving the image ends.
OUTSIDE_IMAGE = -1e9


def arc_length(points: NDArray) -> NDArray:
    """Cumulative arc length (n,) of a polyline (n, 2)."""
    return np.r_[0.0, np.cumsum(np.hypot(*np.diff(points, axis=0).T))]


def smoothed_length(points: NDArray, sigma_px: float) -> float:
    """Arc length (px) of a polyline (n, 2) of about 1 px spacing after a Gaussian smoothing of sigma_px
    along it, the end points kept: a ragged mask makes the midpoints wiggle, which lengthens the raw arc
    (2-3 % on a straight body, issue 13 case 7), not the body."""
    spacing = arc_length(points)[-1] / max(len(points) - 1, 1)
    sigma = sigma_px / max(spacing, 1e-9)
    if sigma < 0.5 or len(points) < 5:
        return float(arc_length(points)[-1])
    pad = min(len(points) - 1, int(np.ceil(4 * sigma)))
    padded = np.pad(points, ((pad, pad), (0, 0)), mode="reflect", reflect_type="odd")  # keeps the ends put
    smooth = ndimage.gaussian_filter1d(padded, sigma, axis=0, mode="nearest")[pad:len(padded) - pad]
    return float(arc_length(smooth)[-1])


def root_tangent(points: NDArray, thickness: float) -> NDArray:
    """Unit tangent (2,) of a centreline (n, 2, about 1 px apart) at points[0]: the derivative there of a
    quadratic fitted over its first tenth of a thickness of arc (at least 5 points). A centreline's last
    0.6 thickness at either end is one polynomial (``centreline._end_fit``), at a clamped end the cubic
    leaving the clamp face along the face's normal, so the short stretch is not noisy. Over half a
    thickness the fit took in that cubic's turn towards the line further in (0.56 degrees on the ragged
    hard case, its tip 1.2 % of L off); a quartic over the whole rest line was 0.1-0.6 degrees off
    on both the ragged body and the sagging PneuNet."""
    s = arc_length(points)
    sel = s <= max(0.1 * float(thickness), s[min(4, len(s) - 1)])
    if sel.sum() < 3:
        return unit(points[min(1, len(points) - 1)] - points[0])
    c = np.polyfit(s[sel], points[sel], 2)  # (3, 2): the rows are the coefficients of s^2, s, 1
    return unit(c[1])


def unit(v: NDArray) -> NDArray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def normals(tangents: NDArray) -> NDArray:
    """Unit tangents (n, 2) turned by +90 degrees in (u, v)."""
    return np.stack([-tangents[:, 1], tangents[:, 0]], 1)


def resample(points: NDArray, step: float, smooth: float = 0.0) -> tuple[NDArray, NDArray]:
    """Uniform arc-length samples (n, 2) and unit tangents (n, 2) of a polyline, optionally smoothed
    (a smoothing spline whose residual budget is `smooth` px^2 per point)."""
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) < 2:
        raise ExtractionError("the centreline could not be followed (fewer than 2 points)")
    s = arc_length(points)
    keep = np.r_[True, np.diff(s) > 1e-9]
    points, s = points[keep], s[keep]
    if len(points) < 2:
        raise ExtractionError("the centreline could not be followed (fewer than 2 distinct points)")
    if len(points) < 4:
        n = max(2, int(np.ceil(s[-1] / step)) + 1)
        su = np.linspace(0, s[-1], n)
        q = np.stack([np.interp(su, s, points[:, 0]), np.interp(su, s, points[:, 1])], 1)
    else:
        tck, _ = interpolate.splprep(points.T, u=s / s[-1], s=smooth * len(points), k=3)
        dense = np.stack(interpolate.splev(np.linspace(0, 1, max(200, 4 * len(points))), tck), 1)
        sd = arc_length(dense)
        su = np.linspace(0, sd[-1], max(2, int(round(sd[-1] / step)) + 1))
        q = np.stack([np.interp(su, sd, dense[:, 0]), np.interp(su, sd, dense[:, 1])], 1)
    t = np.gradient(q, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    return q, t


def sample(image: NDArray, points: NDArray, outside: float = OUTSIDE_IMAGE) -> NDArray:
    """Bilinear samples of a float image at points (..., 2); `outside` beyond the image."""
    return ndimage.map_coordinates(image, [points[..., 1], points[..., 0]], order=1, mode="constant", cval=outside)


def sample_nearest_edge(image: NDArray, points: NDArray) -> NDArray:
    """Bilinear samples at points (..., 2), the edge value continued beyond the image."""
    return ndimage.map_coordinates(image, [points[..., 1], points[..., 0]], order=1, mode="nearest")


def first_exit(profile: NDArray, level: float | NDArray, offsets: NDArray) -> NDArray:
    """Sub-pixel distance along each row of profile (n, k) to its first fall below level; NaN if none
    (or if the row starts below level)."""
    below = profile <= level
    k = np.argmax(below, axis=1)
    rows = np.arange(len(k))
    ok = below[rows, k] & (k > 0) & (profile[:, 0] > level)
    k = np.clip(k, 1, profile.shape[1] - 1)
    f0, f1 = profile[rows, k - 1], profile[rows, k]
    frac = np.clip((f0 - level) / np.maximum(f0 - f1, 1e-12), 0, 1)
    out = offsets[k - 1] + frac * (offsets[k] - offsets[k - 1])
    return np.where(ok, out, np.nan)


def to_full_resolution(points: NDArray, factor: int) -> NDArray:
    """Working-image pixel coordinates -> photo pixel coordinates (pixel centres of the area average)."""
    return (np.asarray(points, float) + 0.5) * factor - 0.5 if factor != 1 else np.asarray(points, float)


def line_side(points: NDArray, line: NDArray) -> NDArray:
    """Signed distance (px) of points (..., 2) from the line through line[0], line[1] (2, 2); positive
    on the left of line[0] -> line[1] in (u, v)."""
    a, b = np.asarray(line[0], float), np.asarray(line[1], float)
    d = unit(b - a)
    rel = np.asarray(points, float) - a
    return rel[..., 0] * -d[1] + rel[..., 1] * d[0]
