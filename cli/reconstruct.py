"""`msc reconstruct`: point file or folder of photos -> shapes.json (ANCF nodal coordinates per frame)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from .main import app

_EXAMPLE = (
    "Examples:\n\n"
    "  msc reconstruct points.csv --elements 8 --length 0.5 --height 0.2 --out shapes.json\n\n"
    "  msc reconstruct imgs/ --elements 8 --scale 2000 --out shapes.json   (folder of photos)\n\n"
    "Point files: CSV with header frame,time,x1,x2,X,Y[,weight] (s, m), .npz with the same arrays, or the "
    "msc.pointcloud/1 JSON of the imaging stage. x1, x2 are material coordinates in the straight body "
    "(x1 in [0, L], x2 in [-H/2, H/2]); X, Y the measured positions."
)


def _fail(message: str, code: int = 1) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _parse_color_range(text: str):
    try:
        low, high = text.split(":")
        bounds = tuple(tuple(int(v) for v in part.split(",")) for part in (low, high))
    except ValueError:
        bounds = None
    # OpenCV's HSV ranges: h 0-179, s and v 0-255
    if bounds is None or any(len(b) != 3 or not (0 <= b[0] <= 179 and 0 <= b[1] <= 255 and 0 <= b[2] <= 255)
                             for b in bounds):
        raise typer.BadParameter(f"expected H1,S1,V1:H2,S2,V2 with h in 0-179 and s, v in 0-255 "
                                 f"(e.g. 35,60,40:85,255,255), got {text!r}", param_hint="--color-range")
    return bounds


@app.command("reconstruct", help="Fit ANCF nodal coordinates (positions and gradients) to measured points "
             "(paper Sect. 7, Eq. 18) and write shapes.json.\n\n" + _EXAMPLE)
def reconstruct_command(
    input_path: Annotated[Path, typer.Argument(metavar="INPUT", help="Point file (.csv, .npz, .json) or a folder of photos.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output shapes.json (msc.shapes/1).")] = Path("shapes.json"),
    elements: Annotated[int, typer.Option("--elements", "-n", min=1, help="Number of ANCF elements.")] = 8,
    length: Annotated[Optional[float], typer.Option("--length", help="Body length L in m (from a .json/.npz file or the photos if omitted).")] = None,
    height: Annotated[Optional[float], typer.Option("--height", help="Body height H in m (default: from the file, or the rest thickness in the photos).")] = None,
    width: Annotated[Optional[float], typer.Option("--width", help="Out-of-plane width in m (recorded only).")] = None,
    method: Annotated[str, typer.Option("--method", help="auto | least-squares | mass-matrix (Eq. 18 with the exact mass matrix).")] = "auto",
    scale: Annotated[Optional[float], typer.Option("--scale", metavar="PX_PER_M", help="Photos: image scale in pixels per metre.")] = None,
    marker_size: Annotated[Optional[float], typer.Option("--marker-size", metavar="M", help="Photos: side of an ArUco marker in view, m (scale from the marker).")] = None,
    fixed_end: Annotated[str, typer.Option("--fixed-end", help="Photos: left | right | top | bottom | auto.")] = "auto",
    color_range: Annotated[Optional[str], typer.Option("--color-range", metavar="H1,S1,V1:H2,S2,V2", help="Photos: HSV range of the body (default: automatic segmentation).")] = None,
    markers: Annotated[bool, typer.Option("--markers", help="Photos: use coloured dot markers at known material positions.")] = False,
    no_log: Annotated[bool, typer.Option("--no-log", help="Write no <OUT stem>_reconstruct.rrd / .mcap logs beside the output.")] = False,
) -> None:
    """Parse and check the options, open the logs beside OUT, and run extraction (for a folder) and
    reconstruction; the logs are closed on every way out."""
    from pipeline.record_files import open_recorders

    inputs = sorted(p for p in input_path.iterdir() if p.is_file()) if input_path.is_dir() else (
        [input_path] if input_path.is_file() else [])
    _check_options(method, length, height, width, scale, marker_size, fixed_end, out)
    if color_range:
        _parse_color_range(color_range)  # a bad range is a usage error before any log is opened
    if not input_path.exists():
        _fail(f"{input_path}: no such file or folder; check the path")
    if no_log:
        _run(input_path, out, elements, length, height, width, method, scale, marker_size, fixed_end,
             color_range, markers, None)
        return
    name = f"{out.stem}_reconstruct"
    try:
        try:
            with open_recorders(out.parent, inputs=inputs, name=name) as recorder:
                _run(input_path, out, elements, length, height, width, method, scale, marker_size, fixed_end,
                     color_range, markers, recorder)
        except OSError as exc:  # the logs cannot be opened, written or closed (e.g. a read-only folder)
            _fail(f"{exc.filename or out.parent}: {exc.strerror or exc} (opening the logs beside {out}); "
                  "give --out in a writable folder, or --no-log")
    except typer.Exit as exc:
        if exc.exit_code:  # bad input: leave nothing behind, not even the logs of the failed attempt
            for suffix in (".rrd", ".mcap"):
                try:
                    (out.parent / f"{name}{suffix}").unlink(missing_ok=True)
                except OSError:  # e.g. out.parent is a file: there is nothing to remove
                    pass
        raise


def _check_options(method, length, height, width, scale, marker_size, fixed_end, out) -> None:
    import numpy as np

    method_key = method.strip().lower().replace("-", "_")
    if method_key not in ("auto", "least_squares", "mass_matrix"):
        raise typer.BadParameter(f"{method!r}; use auto, least-squares or mass-matrix", param_hint="--method")
    for name, value in (("--length", length), ("--height", height), ("--width", width), ("--scale", scale),
                        ("--marker-size", marker_size)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise typer.BadParameter(f"must be a positive number, got {value}", param_hint=name)
    if fixed_end not in ("auto", "left", "right", "top", "bottom"):
        raise typer.BadParameter(f"{fixed_end!r}; use left, right, top, bottom or auto", param_hint="--fixed-end")
    if out.exists() and out.is_dir():
        _fail(f"{out}: is a folder; --out must name a file such as shapes.json", 2)
    if out.parent.exists() and not out.parent.is_dir():
        _fail(f"{out.parent}: is a file, not a folder; give --out as FOLDER/shapes.json", 2)


def _run(input_path, out, elements, length, height, width, method, scale, marker_size, fixed_end,
         color_range, markers, recorder) -> None:
    from pipeline.reconstruct import ReconstructionError, reconstruct
    from pipeline.record import NULL_RECORDER
    from pipeline.shapes_io import InputFileError, read_points, write_shapes

    method_key = method.strip().lower().replace("-", "_")
    recorder = NULL_RECORDER if recorder is None else recorder

    extraction = None
    if input_path.is_dir():
        colors = _parse_color_range(color_range) if color_range else None
        try:
            from pipeline.extract import ExtractionError, ExtractOptions, extract_folder, write_overlays
        except ImportError as exc:
            _fail(f"{input_path}: reading photos needs the imaging stage (pipeline.extract), which is not "
                  f"available in this build ({exc}); give a point file instead")
        options = ExtractOptions(scale_px_per_m=scale, marker_size_m=marker_size, length_m=length,
                                 fixed_end=fixed_end, color_range=colors, markers=markers)
        try:
            extraction = extract_folder(input_path, options, recorder)
        except ExtractionError as exc:
            _fail(str(exc))
        cloud = extraction.cloud
        length_m = length if length is not None else extraction.length_m
        height_m = height if height is not None else extraction.height_m
    else:
        if not input_path.exists():
            _fail(f"{input_path}: no such file or folder; check the path")
        try:
            points = read_points(input_path)
        except InputFileError as exc:
            _fail(str(exc))
        cloud = points.cloud
        length_m = length if length is not None else points.length_m
        height_m = height if height is not None else points.height_m
        width = width if width is not None else points.width_m
        missing = [n for n, v in (("--length", length_m), ("--height", height_m)) if v is None]
        if missing:
            _fail(f"{input_path}: the file does not state the body's {' and '.join(m[2:] for m in missing)}; "
                  f"give {' and '.join(missing)} in m", 2)

    try:
        frames = reconstruct(cloud, (elements, length_m, height_m, width), method_key, recorder)
    except ReconstructionError as exc:
        _fail(str(exc))

    try:
        write_shapes(out, frames, source=str(input_path))
    except OSError as exc:
        _fail(f"{out}: cannot write ({exc.strerror or exc})")
    overlays = []
    if extraction is not None:
        try:
            overlays = write_overlays(extraction, frames, out.parent / f"{out.stem}_overlays")
        except (ExtractionError, OSError) as exc:
            _fail(f"{out.parent / (out.stem + '_overlays')}: cannot write overlays ({exc})")

    _summary(frames, out, len(cloud.frame), overlays)


def _summary(frames, out: Path, n_points: int, overlays) -> None:
    rms_mm = 1e3 * frames.rms_residual_m
    max_mm = 1e3 * frames.max_residual_m
    typer.echo(f"reconstructed {len(frames.times_s)} frame(s), {n_points} points, {frames.n_elements} elements "
               f"(L = {frames.length_m:g} m, H = {frames.height_m:g} m), method {frames.method}")
    typer.echo(f"{'frame':>5}  {'time (s)':>10}  {'RMS (mm)':>10}  {'max (mm)':>10}")
    shown = range(len(frames.times_s)) if len(frames.times_s) <= 12 else [*range(5), None, *range(len(frames.times_s) - 5, len(frames.times_s))]
    for k in shown:
        if k is None:
            typer.echo(f"{'...':>5}")
            continue
        typer.echo(f"{k:>5}  {frames.times_s[k]:>10.4g}  {rms_mm[k]:>10.4g}  {max_mm[k]:>10.4g}")
    typer.echo(f"wrote {out}" + (f" and {len(overlays)} overlay(s) in {out.parent / (out.stem + '_overlays')}" if overlays else ""))
