"""`msc control PLAN.yaml --out RUN/`: inverse dynamics of a motion/shape plan, forward check, outputs."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from enum import Enum
from typing import Annotated, Optional

import typer

from .main import app

EXIT_OK, EXIT_INPUT, EXIT_USAGE, EXIT_NUMERICAL = 0, 1, 2, 3


class FigureFormat(str, Enum):
    png = "png"
    svg = "svg"
    pdf = "pdf"
    none = "none"


class _Progress:
    """One stderr line per stage, plus a percentage on stages that take longer than a second."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.start: dict[str, float] = {}
        self.last = 0.0

    def __call__(self, stage: str, fraction: float) -> None:
        if self.quiet:
            return
        now = time.perf_counter()
        if fraction <= 0.0 and stage not in self.start:
            self.start[stage] = now
            return
        t0 = self.start.get(stage, now)
        if fraction >= 1.0:
            print(f"  {stage:<10} done in {now - t0:8.3f} s", file=sys.stderr, flush=True)
        elif now - t0 > 1.0 and now - self.last > 0.5:
            self.last = now
            print(f"  {stage:<10} {100 * fraction:5.1f} %", file=sys.stderr, flush=True)


def _open_recorder(no_log: bool, out_dir: Path, plan_path: Path, inputs: dict):
    from pipeline.record import NullRecorder

    if no_log:
        return NullRecorder()
    try:
        from pipeline.record_files import open_recorders
    except ImportError:
        return NullRecorder()
    # a missing input is reported by the stage that reads it, with what to do; hash only what exists
    return open_recorders(out_dir, plan_path, [Path(p) for p in inputs.values() if Path(p).is_file()])


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


@app.command("control")
def control(
    plan_path: Annotated[Path, typer.Argument(metavar="PLAN.yaml", help="The motion/shape plan (see docs/control.md).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Run folder for summary.json, timeseries.npz, CSVs, plots.")],
    figures: Annotated[
        Optional[FigureFormat], typer.Option("--figures", help="Write the run's figures in this format (PNG at 300 dpi), or none; "
                                             "default: the plan's output.plots / output.figures.", case_sensitive=False)
    ] = None,
    no_log: Annotated[bool, typer.Option("--no-log", help="Write no rerun/mcap logs.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress and no summary table.")] = False,
) -> None:
    """Solve the inverse dynamics of a plan (actuation forces for a prescribed motion and shape),
    check it by a forward simulation, and write the results into a run folder.

    Example: msc control examples/paper/example2.yaml --out runs/example2

    Exit codes: 0 ok, 1 invalid input (plan, shapes file), 2 usage, 3 numerical failure.
    """
    from contextlib import nullcontext

    from pipeline.errors import ConvergenceError
    from pipeline.plan import PlanError, load_plan, plan_inputs
    from pipeline.run import run_plan

    try:
        plan = load_plan(plan_path)
    except PlanError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(EXIT_INPUT) from None
    except UnicodeDecodeError as exc:
        typer.echo(f"error: cannot read plan {plan_path}: not UTF-8 text (byte {exc.start}); save it as UTF-8 YAML",
                   err=True)
        raise typer.Exit(EXIT_INPUT) from None
    progress = _Progress(quiet)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        typer.echo(f"error: cannot create the run folder {out}: {exc.strerror or exc}", err=True)
        raise typer.Exit(EXIT_INPUT) from None
    recorder = None
    try:
        recorder = _open_recorder(no_log, out, plan_path, plan_inputs(plan))
        context = recorder if hasattr(recorder, "__enter__") else nullcontext(recorder)
        with context as rec:
            result = run_plan(plan, out, rec if rec is not None else recorder, progress,
                              figures=None if figures is None else figures.value)
    except ConvergenceError as exc:
        typer.echo(f"error: numerical failure: {exc}", err=True)
        raise typer.Exit(EXIT_NUMERICAL) from None
    except (ValueError, FileNotFoundError) as exc:
        typer.echo(f"error: {plan_path}: {exc}", err=True)
        raise typer.Exit(EXIT_INPUT) from None
    except OSError as exc:  # a run folder that cannot be written (read-only, full disk)
        typer.echo(f"error: {exc.filename or out}: {exc.strerror or exc}; give --out a writable folder", err=True)
        raise typer.Exit(EXIT_INPUT) from None
    except FloatingPointError as exc:
        typer.echo(f"error: numerical failure: {exc}", err=True)
        raise typer.Exit(EXIT_NUMERICAL) from None
    finally:
        if recorder is not None and hasattr(recorder, "close"):
            recorder.close()
    if quiet:
        return
    s = result.summary
    rows = [
        ("degrees of freedom", s["n_dof"]),
        ("driving constraints", s["n_constraints"]),
        ("fully constrained", s["fully_constrained"]),
        ("samples", s["n_samples"]),
        ("constraint residual", s["constraint_residual"]),
        ("max tracking error (m)", s["max_tracking_error_m"]),
        ("max gradient error (-)", s["max_gradient_error"]),
        ("max |Q_ca| position dofs (N)", s["max_actuation_position_dof_n"]),
        ("max |Q_ca| gradient dofs (N m)", s["max_actuation_gradient_dof_n_m"]),
    ]
    if s.get("keyframe_times_source"):
        rows.append(("keyframe times from", s["keyframe_times_source"]))
    if s.get("reference", "").startswith("stress-free"):
        rows.append(("reference", s["reference"]))
    if "max_pressure_pa" in s:
        rows += [
            ("pressure method", s.get("pressure_method")),
            ("max pressure (Pa)", s["max_pressure_pa"]),
            ("share the pressure leaves unexplained", s.get("pressure_residual")),
            ("pressure-only tracking error (m)", s.get("pressure_tracking_error_m")),
            ("pressure-only keyframe error (m)", s.get("keyframe_error_m")),
        ]
    rows += [(f"time {k} (s)", v) for k, v in s["stage_seconds"].items()]
    width = max(len(k) for k, _ in rows)
    typer.echo(f"msc control {plan_path} -> {out}")
    for k, v in rows:
        typer.echo(f"  {k:<{width}}  {_fmt(v)}")
    fits = s.get("keyframe_fit") or []
    if fits:
        typer.echo("  keyframe fit (pressure in kPa, +- one standard deviation; misfit of the body driven by it):")
        for f in fits:
            pressures = ", ".join(
                f"{p / 1e3:.2f}" + (f" +- {sd / 1e3:.2f}" if sd == sd else "")
                for p, sd in zip(f["pressures_pa"], f.get("pressure_std_pa", [float("nan")] * len(f["pressures_pa"]))))
            verdict = "" if f["reachable"] else f"  NOT REACHABLE: {f['note']}"
            typer.echo(f"    frame {f['frame']:>3}  t = {f['time_s']:.4g} s  p = [{pressures}]  "
                       f"misfit {f['rms_mm']:.3g} mm RMS, {f['max_mm']:.3g} mm max{verdict}")
    if s.get("forward_message"):
        typer.echo(f"warning: {s['forward_message']}", err=True)
    for k in s.get("unreachable_keyframes") or []:
        typer.echo(f"warning: keyframe {k} is not reachable by the chambers (see summary.json keyframe_fit)", err=True)
