"""`msc control PLAN.yaml --out RUN/`: inverse dynamics of a motion/shape plan, forward check, outputs."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from .console import EXIT_INPUT, EXIT_NUMERICAL, Progress, Quiet, Verbose, check_quiet_verbose, fail, pipe_safe, warn
from .main import app


class FigureFormat(str, Enum):
    png = "png"
    svg = "svg"
    pdf = "pdf"
    none = "none"


def _open_recorder(no_log: bool, out_dir: Path, plan_path: Path, info: dict):
    from msc.pipeline.record import NullRecorder

    if no_log:
        return NullRecorder()
    from msc.pipeline.record_files import open_recorders

    return open_recorders(out_dir, plan_path, info=info, in_child=True)  # the logs encoded on the other core


def _figure_process(fmt: str):
    """The process that draws the run's figures (``pipeline.figure_process``), or none without figures."""
    from contextlib import nullcontext

    if fmt == "none":
        return nullcontext(None)
    from msc.pipeline.figure_process import FigureProcess

    return FigureProcess()


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


@app.command("control")
@pipe_safe
def control(
    plan_path: Annotated[Path, typer.Argument(metavar="PLAN.yaml", help="The motion/shape plan (see docs/control.md).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Run folder for summary.json, timeseries.npz, CSVs, plots.")],
    figures: Annotated[
        Optional[FigureFormat], typer.Option("--figures", help="Write the run's figures in this format (PNG at 300 dpi), or none; "
                                             "default: the plan's output.plots / output.figures.", case_sensitive=False)
    ] = None,
    no_log: Annotated[bool, typer.Option("--no-log", help="Write no rerun/mcap logs.")] = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    """Solve a plan's inverse dynamics and pressures, check them forward, write the run folder.

    The actuation forces for the prescribed motion and shape, the chamber pressures that make them
    (with a pressure section), and a forward simulation of the body driven by them.

    Example: msc control examples/paper/example2.yaml --out runs/example2

    Exit codes: 0 ok, 1 invalid input (plan, shapes file; nothing is left in the run folder), 2 usage,
    3 numerical failure (the logs stay, to see where).
    """
    from contextlib import nullcontext

    from msc.pipeline.errors import ConvergenceError
    from msc.pipeline.plan import PlanError, figure_format, load_plan, plan_inputs

    check_quiet_verbose(quiet, verbose)
    try:
        plan = load_plan(plan_path)
    except PlanError as exc:
        fail(str(exc))
    except UnicodeDecodeError as exc:
        fail(f"cannot read plan {plan_path}: not UTF-8 text (byte {exc.start}); save it as UTF-8 YAML")
    if out.exists() and not out.is_dir():
        fail(f"{out}: is a file; --out must name a run folder")
    from numpy.linalg import LinAlgError

    from msc.pipeline.atomic import StagedRun
    from msc.pipeline.errors import Interrupted

    from .console import CRASH, OUT_OF_MEMORY

    try:  # the run writes into out/.staging-<id>/; out itself changes only when it succeeds
        staged = StagedRun(out)
    except OSError as exc:
        fail(f"cannot create the run folder {out}: {exc.strerror or exc}")
    code = None
    recorder = None
    fmt = figure_format(plan, None if figures is None else figures.value)
    try:
        # the figures are drawn by a second process (started first: it imports matplotlib while this one
        # loads the solvers), on the other core, beside the pressure stage, the logs and the tables; leaving
        # the block on an error or a stop signal ends it before the run folder is filed away
        with _figure_process(fmt) as figure_process:
            from msc.pipeline import run as run_module
            from msc.pipeline.record_files import new_run_id, provenance

            preload = _start_preload()  # the compiled kernels load while the inputs are hashed and the logs open

            # a missing input is reported by the stage that reads it, with what to do; hash only what exists
            inputs = [Path(p) for p in plan_inputs(plan).values() if Path(p).is_file()]
            info = provenance(plan_path, inputs, run_id=new_run_id(), relative_to=out)
            with Progress(quiet) as progress:
                recorder = _open_recorder(no_log, staged.path, plan_path, info)
                preload.join()  # before any stage runs a kernel: no two threads in numba's parallel loops
                context = recorder if hasattr(recorder, "__enter__") else nullcontext(recorder)
                with context as rec:
                    result = run_module.run_plan(plan, staged.path, rec if rec is not None else recorder, progress,
                                                 figures=fmt, provenance=info, figure_process=figure_process)
            recorder = None  # closed by its with block
            if figure_process is not None:  # drawn while the logs closed; every file is there from here on
                figure_process.wait()
        staged.commit()
    except Interrupted:
        _close(recorder)
        staged.abandon(keep=True)
        raise
    except ConvergenceError as exc:
        code, message = EXIT_NUMERICAL, f"numerical failure: {exc}"
    except MemoryError:
        code, message = EXIT_INPUT, OUT_OF_MEMORY
    except LinAlgError as exc:  # a dense solve that a stage did not guard: the numbers are out of scale
        code, message = EXIT_NUMERICAL, (f"numerical failure: a linear solve failed ({exc}); check the plan's scales "
                                         "(lengths, moduli, pressures, time steps) or reduce solver.time_step_s")
    except (ValueError, FileNotFoundError) as exc:
        code, message = EXIT_INPUT, f"{plan_path}: {exc}"
    except OSError as exc:  # a run folder that cannot be written (read-only, full disk)
        code, message = EXIT_INPUT, f"{staged.final(exc.filename or out)}: {exc.strerror or exc}; give --out a writable folder"
    except (FloatingPointError, OverflowError) as exc:
        code, message = EXIT_NUMERICAL, f"numerical failure: {exc}; check the plan's scales or reduce solver.time_step_s"
    except BaseException:  # a bug (exit 4): its logs, and the traceback, go to out/failed-<time>/
        _close(recorder)
        CRASH["folder"] = staged.abandon(keep=True)
        raise
    if code is not None:
        _close(recorder)
        # bad input: leave nothing behind; a numerical failure keeps its logs in out/failed-<time>/
        kept = staged.abandon(keep=code != EXIT_INPUT)
        fail(message + (f" (its logs: {kept})" if kept else ""), code)
    _report(result, plan_path, out, quiet, verbose)


def _start_preload():
    """A thread that loads the inverse's compiled kernels from numba's cache (pipeline.warmup.preload_kernels)."""
    import threading

    from msc.pipeline.warmup import preload_kernels

    def load() -> None:
        try:
            preload_kernels()
        except Exception:  # noqa: BLE001  only a head start: the run itself reports whatever fails
            pass

    thread = threading.Thread(target=load, name="msc-preload", daemon=True)
    thread.start()
    return thread


def _close(recorder) -> None:
    """Close the logs of a run that failed (their with block may not have been entered)."""
    if recorder is not None and hasattr(recorder, "close"):
        try:
            recorder.close()
        except OSError:  # a full disk: the logs are lost with the run
            pass


def _report(result, plan_path: Path, out: Path, quiet: bool, verbose: bool) -> None:
    s = result.summary
    if not quiet:
        _table(s, plan_path, out)
    if verbose:
        typer.echo(f"  run id {s.get('run_id')}, plan sha256 {s.get('plan_sha256')}, {len(s.get('inputs') or {})} "
                   "hashed input(s)")
        logs = [name for name in ("run.rrd", "run.mcap") if (out / name).is_file()]
        for name in list(result.files) + list(s.get("pressure_files") or []) + logs:
            typer.echo(f"  wrote {out / name}")
    if s.get("forward_message"):
        warn(s["forward_message"])
    for k in s.get("unreachable_keyframes") or []:
        warn(f"keyframe {k} is not reachable by the chambers (see summary.json keyframe_fit)")
    for message in s.get("pressure_warnings") or []:
        warn(f"pressure schedule: {message}")


def _table(s: dict, plan_path: Path, out: Path) -> None:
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
        ]
        fit = s.get("pressure_fit") or {}
        if s.get("pressure_method") == "fit" and fit.get("fit_to"):
            how = fit["fit_to"] if not fit.get("dynamic") else \
                f"{fit['fit_to']} (penalty {fit.get('penalty')}, smoothness {fit.get('smoothness'):.3g})"
            rows.append(("pressure fit to", how))
        rows += [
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
