"""`msc sweep SWEEP.yaml --out SWEEP/`: many runs of one plan on Dask, results in SWEEP/results.parquet;
`msc sweep --uncertainty RUN/plan.yaml ...`: the schedule's uncertainty band."""

from __future__ import annotations

import json
import sys
import time
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from .console import EXIT_INPUT, EXIT_NUMERICAL, EXIT_USAGE, Quiet, Verbose, check_quiet_verbose, fail, pipe_safe, \
    stderr_is_terminal, warn
from .main import app

#: Exit code of a sweep stopped by Ctrl-C (128 + SIGINT, as shells report it); --resume continues it.
EXIT_INTERRUPTED = 130


def _interrupts() -> tuple[type[BaseException], ...]:
    """KeyboardInterrupt, and the Interrupted that cli.main.run raises on SIGINT/SIGTERM/SIGHUP."""
    import msc.pipeline.errors

    stop = getattr(msc.pipeline.errors, "Interrupted", None)
    return (KeyboardInterrupt,) + ((stop,) if stop is not None else ())


_INTERRUPTS = _interrupts()


class FigureFormat(str, Enum):
    png = "png"
    svg = "svg"
    pdf = "pdf"
    none = "none"


_HELP = (
    "Run many variants of one plan on Dask (a LocalCluster of one process per core, or a cluster by "
    "--scheduler) and collect one row per run in SWEEP/results.parquet, streamed as runs finish.\n\n"
    "Examples:\n\n"
    "  msc sweep examples/sweep/chamber_layout.yaml --out runs/layout --workers 2\n\n"
    "  msc sweep examples/sweep/chamber_layout.yaml --out runs/layout --resume   (after an interrupt)\n\n"
    "  msc sweep --uncertainty runs/demo/plan.yaml --photo-noise-px 0.5 --material-cv 0.1 --samples 200 "
    "--out runs/demo_band\n\n"
    "  msc sweep sweep.yaml --out SWEEP --scheduler tcp://head-node:8786   (see docs/sweep.md)\n\n"
    "A run that fails is a row with status failed and its error; a worker that dies has its run retried "
    "on another. Exit codes: 0 done (also with failed runs), 1 invalid input (sweep, plan, photos; or "
    "every run failed on its input), 2 usage, 3 every run failed numerically, 130 interrupted (--resume "
    "continues)."
)


class SweepProgress:
    """done / failed / remaining and runs per second on stderr: a rich bar on a terminal, a plain line
    every PLAIN_INTERVAL_S when piped, nothing with -q."""

    PLAIN_INTERVAL_S = 5.0

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.live = stderr_is_terminal() and not quiet
        self._bar = None
        self._task = None
        self._last = 0.0
        self._state = None
        self._shown = None  # the done count of the last plain line

    def __enter__(self) -> "SweepProgress":
        if self.live:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, \
                TimeRemainingColumn

            self._bar = Progress(TextColumn("  sweep"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                                 TimeRemainingColumn(), TextColumn("{task.fields[note]}"),
                                 console=Console(stderr=True), transient=False)
            self._bar.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
        elif self._state is not None and not self.quiet and self._shown is not self._state.done:
            self._line(self._state)

    @staticmethod
    def note(state) -> str:
        return (f"{state.failed} failed, {state.remaining} remaining, {state.rate_per_s:.2f} runs/s"
                + (f", {state.skipped} done before" if state.skipped else ""))

    def _line(self, state) -> None:
        self._shown = state.done
        eta = f", about {_duration(state.remaining / state.rate_per_s)} left" if state.rate_per_s > 0 and \
            state.remaining else ""
        print(f"  sweep: {state.skipped + state.done}/{state.total} done, {self.note(state)}{eta}", file=sys.stderr,
              flush=True)

    def __call__(self, state) -> None:
        if self.quiet:
            return
        self._state = state
        if self._bar is not None:
            if self._task is None:
                self._task = self._bar.add_task("sweep", total=state.total, completed=state.skipped, note="")
            self._bar.update(self._task, completed=state.skipped + state.done, note=self.note(state))
            return
        now = time.monotonic()
        if now - self._last >= self.PLAIN_INTERVAL_S or state.remaining == 0:
            self._last = now
            self._line(state)


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


def _photos_of(plan, plan_path: Path, photos: Optional[Path], noise_correlation_px: float) -> dict:
    """The photos section for --uncertainty: the photos the plan's shapes.json came from (its source,
    or --photos), read again with that file's elements, length and method."""
    from msc.pipeline.sweep.spec import _shapes_fields

    fields = _shapes_fields(plan)
    if not fields:
        fail(f"{plan_path}: the plan reads no shapes.json, so there are no photos to add noise to; "
             "drop --photo-noise-px", EXIT_USAGE)
    value = plan
    for part in fields[0]:
        value = getattr(value, part)
    shapes_path = plan.resolve(value)
    try:
        doc = json.loads(shapes_path.read_text(encoding="utf-8"))
        mesh = doc["mesh"]
        elements, length_m = int(mesh["n_elements"]), float(mesh["length_m"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        fail(f"{shapes_path}: cannot read the plan's shapes ({exc}); make it with `msc reconstruct`")
    if photos is None:
        source = Path(str(doc.get("source") or ""))
        candidates = [source] if source.is_absolute() else [source, shapes_path.parent / source]
        photos = next((c for c in candidates if str(source) and c.is_dir()), None)
        if photos is None:
            fail(f"{shapes_path} was made from {str(source) or 'unknown photos'!r}, which is not a folder here: give "
                 "--photos DIR (the photos the shapes came from)", EXIT_USAGE)
    if not photos.is_dir():
        fail(f"{photos}: not a folder of photos; give --photos DIR", EXIT_USAGE)
    method = str(doc.get("method") or "auto")
    return {"folder": str(photos.resolve()), "elements": elements,
            "method": method if method in ("least_squares", "mass_matrix") else "auto",
            "extract": {"length_m": length_m}, "noise_correlation_px": noise_correlation_px}


def _earlier_uncertainty(out: Path) -> dict | None:
    """The uncertainty settings of an earlier session in out (its summary.json), or None."""
    try:
        earlier = json.loads((out / "summary.json").read_text(encoding="utf-8")).get("uncertainty")
    except (OSError, ValueError, AttributeError):
        return None
    if not isinstance(earlier, dict):
        return None
    return {k: earlier.get(k) for k in ("photo_noise_px", "material_cv", "noise_correlation_px")}


def _mcap_name(out: Path) -> str:
    """sweep.mcap for the first session, sweep.resume<k>.mcap for later ones (each session its own log)."""
    if not (out / "sweep.mcap").exists():
        return "sweep"
    k = 1
    while (out / f"sweep.resume{k}.mcap").exists():
        k += 1
    return f"sweep.resume{k}"


@app.command("sweep", help=_HELP)
@pipe_safe
def sweep_command(
    sweep_path: Annotated[Optional[Path], typer.Argument(metavar="SWEEP.yaml", help="The sweep: base plan, parameters, design, what to collect (docs/sweep.md).")] = None,
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Sweep folder: results.parquet, sweep.json, summary.json, sweep.mcap.")] = None,
    workers: Annotated[Optional[int], typer.Option("--workers", "-w", min=1, help="LocalCluster worker processes (one thread each); default: the cores.")] = None,
    scheduler: Annotated[Optional[str], typer.Option("--scheduler", metavar="ADDRESS", help="Use a running Dask scheduler (tcp://host:8786) instead of a LocalCluster.")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Run only the rows missing from SWEEP/results.parquet.")] = False,
    retry_failed: Annotated[bool, typer.Option("--retry-failed", help="With --resume: run the failed rows again too.")] = False,
    keep_runs: Annotated[bool, typer.Option("--keep-runs", help="Keep each run's plan, summary, pressure files and MCAP log in SWEEP/runs/RUN_ID/.")] = False,
    uncertainty: Annotated[Optional[Path], typer.Option("--uncertainty", metavar="PLAN.yaml", help="Uncertainty mode: sample this plan with photo noise and material spread; writes pressure_band.csv and .png.")] = None,
    photo_noise_px: Annotated[float, typer.Option("--photo-noise-px", min=0.0, help="Uncertainty: standard deviation of the noise on the extracted photo points, px.")] = 0.0,
    material_cv: Annotated[float, typer.Option("--material-cv", min=0.0, help="Uncertainty: coefficient of variation of Young's modulus (lognormal factor).")] = 0.0,
    samples: Annotated[int, typer.Option("--samples", min=2, help="Uncertainty: number of sampled runs (plus the nominal run).")] = 100,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Uncertainty: seed of the draws and the noise.")] = 0,
    photos: Annotated[Optional[Path], typer.Option("--photos", metavar="DIR", help="Uncertainty: the photos the plan's shapes came from (default: the source named in shapes.json).")] = None,
    noise_correlation_px: Annotated[float, typer.Option("--noise-correlation-px", min=0.0, help="Uncertainty: correlation length of the photo noise along the body, px (0: independent per point).")] = 0.0,
    figures: Annotated[FigureFormat, typer.Option("--figures", case_sensitive=False, help="Uncertainty: format of pressure_band, or none.")] = FigureFormat.png,
    no_log: Annotated[bool, typer.Option("--no-log", help="Write no sweep.mcap.")] = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    from msc.pipeline.sweep import SweepError, load_sweep, prepare, read_results, sweep_from_spec
    from msc.pipeline.sweep.engine import EngineOptions, check_folder, run_sweep, write_summary

    check_quiet_verbose(quiet, verbose)
    if (sweep_path is None) == (uncertainty is None):
        fail("give a SWEEP.yaml, or --uncertainty PLAN.yaml (not both)", EXIT_USAGE)
    if out is None:
        fail("give --out SWEEP_FOLDER (where results.parquet goes)", EXIT_USAGE)
    if sweep_path is not None and (photo_noise_px or material_cv or photos is not None or noise_correlation_px):
        fail("--photo-noise-px, --material-cv, --photos and --noise-correlation-px go with --uncertainty; in a "
             "SWEEP.yaml give them as parameters (docs/sweep.md)", EXIT_USAGE)
    if uncertainty is not None and not (photo_noise_px > 0 or material_cv > 0):
        fail("--uncertainty needs --photo-noise-px PX and/or --material-cv CV (what is uncertain)", EXIT_USAGE)
    if workers is not None and scheduler is not None:
        fail("give --workers (a LocalCluster here) or --scheduler (a running cluster), not both", EXIT_USAGE)
    if retry_failed and not resume:
        fail("--retry-failed goes with --resume", EXIT_USAGE)
    if out.exists() and not out.is_dir():
        fail(f"{out}: is a file; --out must name a sweep folder")

    try:
        if uncertainty is not None:
            from msc.pipeline.plan import PlanError, load_plan
            from msc.pipeline.sweep.uncertainty import uncertainty_spec

            try:
                plan = load_plan(uncertainty)
            except PlanError as exc:
                fail(str(exc))
            section = _photos_of(plan, uncertainty, photos, noise_correlation_px) if photo_noise_px > 0 else None
            spec = uncertainty_spec(uncertainty, photo_noise_px, material_cv, samples, seed, section)
            sweep = sweep_from_spec(spec, out / "sweep.yaml")
        else:
            sweep = load_sweep(sweep_path)
        prepared = prepare(sweep, keep_files=keep_runs)
        check_folder(prepared, out, resume)
    except SweepError as exc:
        fail(str(exc))
    for message in prepared.warnings:
        warn(message)
    if uncertainty is not None:
        from msc.pipeline import atomic

        out.mkdir(parents=True, exist_ok=True)
        atomic.write_text(out / "sweep.yaml", "# made by msc sweep --uncertainty; "
                          f"`msc sweep {out / 'sweep.yaml'} --out {out} --resume` continues it\n" + sweep.text)

    # a sweep made by --uncertainty and resumed from its SWEEP/sweep.yaml keeps its band
    earlier = _earlier_uncertainty(out) if uncertainty is None else None
    options = EngineOptions(workers=workers, scheduler=scheduler, resume=resume, retry_failed=retry_failed)
    code, message, outcome = None, "", None
    try:
        with SweepProgress(quiet) as progress:
            if no_log:
                outcome = run_sweep(prepared, out, options, on_progress=progress)
            else:
                from msc.pipeline.record_files import open_recorders

                log_source = out / "sweep.yaml" if uncertainty is not None else sweep.path
                with open_recorders(out, log_source, prepared.inputs, rrd=False, mcap=True,
                                    name=_mcap_name(out)) as recorder:
                    outcome = run_sweep(prepared, out, options, recorder, on_progress=progress)
    except _INTERRUPTS as exc:
        code = getattr(exc, "exit_code", EXIT_INTERRUPTED)
        message = (f"{exc or 'interrupted'}; the finished runs are in {out / 'results.parquet'}: run the same command "
                   "with --resume to do the rest")
    except SweepError as exc:
        code, message = EXIT_INPUT, str(exc)
    except OSError as exc:
        code, message = EXIT_INPUT, f"{exc.filename or out}: {exc.strerror or exc}; give --out a writable folder"
    if code is not None:
        fail(message, code)

    extra, band_lines = {}, []
    table = read_results(out / "results.parquet", prepared.schema)
    if uncertainty is not None or earlier is not None:
        from msc.pipeline.errors import InputError
        from msc.pipeline.sweep.uncertainty import band_summary, describe, pressure_band, write_band

        try:
            band = pressure_band(table)
        except InputError as exc:
            warn(f"no uncertainty band: {exc}")
        else:
            files = write_band(band, out, figures.value)
            settings = earlier or {"photo_noise_px": photo_noise_px, "material_cv": material_cv,
                                   "noise_correlation_px": noise_correlation_px}
            extra["uncertainty"] = {**band_summary(band), **settings, "files": files}
            band_lines = describe(band)
    summary = write_summary(out, prepared, outcome, extra)
    _report(summary, table, out, band_lines, quiet, verbose)


def _report(summary: dict, table, out: Path, band_lines: list[str], quiet: bool, verbose: bool) -> None:
    last = summary["last_session"]
    if not quiet:
        typer.echo(f"msc sweep -> {out}")
        rows = [
            ("runs", summary["runs"]), ("ok", summary["ok"]), ("failed", summary["failed"]),
            ("missing", summary["missing"]), ("ran now", last["ran"]), ("done before", last["skipped"]),
            ("workers (threads)", last["workers"]), ("start-up (s)", f"{last['startup_s']:.3g}"),
            ("runs (s)", f"{last['runs_s']:.4g}"), ("throughput (runs/s)", f"{last['runs_per_s']:.3g}"),
        ]
        width = max(len(k) for k, _ in rows)
        for k, v in rows:
            typer.echo(f"  {k:<{width}}  {v}")
        for line in band_lines:
            typer.echo(line)
    if verbose:
        for name in ("results.parquet", "sweep.json", "summary.json"):
            typer.echo(f"  wrote {out / name}")
    if summary["failed"]:
        failed = [r for r in table.select(["index", "status", "error_kind", "error"]).to_pylist() if r["status"] != "ok"]
        for r in failed[:3]:
            warn(f"run {r['index']} failed ({r['error_kind']}): {r['error'].splitlines()[0] if r['error'] else ''}")
        more = f" ({len(failed) - 3} more)" if len(failed) > 3 else ""
        warn(f"{summary['failed']} of {summary['runs']} runs failed{more}; their errors are in the error column of "
             f"{out / 'results.parquet'}")
        if not summary["ok"]:
            kinds = summary["failed_by_kind"]
            fail("no run succeeded", EXIT_NUMERICAL if kinds.get("numerical", 0) >= max(kinds.values()) else EXIT_INPUT)
    if summary["missing"]:
        warn(f"{summary['missing']} runs are missing; run the same command with --resume")
