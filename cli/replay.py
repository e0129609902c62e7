"""`msc replay`: summarize an MCAP run log, export a channel to CSV, convert to .rrd."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typing import Annotated

import typer

from .console import EXIT_INPUT, EXIT_USAGE, Quiet, Verbose, check_quiet_verbose, fail, pipe_safe, warn
from .main import app



def _fmt_s(t: float | None) -> str:
    return "-" if t is None else f"{t:.6g}"


@app.command("replay")
@pipe_safe
def replay(
    log: Annotated[Path, typer.Argument(help="A run's MCAP log, e.g. RUN/run.mcap.", show_default=False, metavar="LOG")],
    topic: Annotated[
        str | None, typer.Option("--topic", "-t", help="A channel to print or export, e.g. /pressure/channels.")
    ] = None,
    start: Annotated[float | None, typer.Option("--start", help="First simulation time to include, s.")] = None,
    end: Annotated[float | None, typer.Option("--end", help="Last simulation time to include, s.")] = None,
    csv: Annotated[
        Path | None, typer.Option("--csv", help="Write the --topic channel to this CSV (time_s + one column per channel).")
    ] = None,
    to_rrd: Annotated[Path | None, typer.Option("--to-rrd", help="Convert the whole log to a rerun .rrd file.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary (or the --topic channel) as JSON.")] = False,
    quiet: Quiet = False,
    verbose: Verbose = False,
) -> None:
    """Summarize a run log, print or export a channel, or convert it to rerun.

    The summary lists the stages, the channels, their message counts and the time range.

    Examples:

      msc replay run/run.mcap

      msc replay run/run.mcap --topic /pressure/channels --start 0.5 --end 2 --csv p.csv

      msc replay run/run.mcap --to-rrd run/replay.rrd   (then: rerun run/replay.rrd)

      msc replay run/run.mcap --json | jq .stages

    Exit codes: 0 done (also when the reader of a pipe stops early, as `| head` does), 1 missing or
    unreadable log, 2 bad usage (unknown topic, --csv without --topic).
    """
    from msc.pipeline import replay as rp

    check_quiet_verbose(quiet, verbose)
    if csv is not None and topic is None:
        fail("--csv needs --topic (run `msc replay LOG` to list the topics)", EXIT_USAGE)
    for option, value in (("--start", start), ("--end", end)):
        if value is not None and value != value:
            fail(f"{option} must be a time in s, got {value}", EXIT_USAGE)
    if start is not None and end is not None and end < start:
        fail(f"--end {end} is before --start {start}", EXIT_USAGE)
    if as_json and (csv is not None or to_rrd is not None):
        fail("--json prints to stdout; give it without --csv and --to-rrd", EXIT_USAGE)
    try:
        run = rp.read_run(log)
        if not run.complete:
            warn(f"{log} has no summary (the run was interrupted); showing the recovered chunks")
        if topic is not None:
            names, times, values = rp.series_table(run, topic, start, end)
            if csv is not None:
                rp.write_csv(csv, names, times, values)
                if not quiet:
                    typer.echo(f"wrote {len(times)} samples x {len(names)} channels of {topic} to {csv}")
            elif as_json:
                typer.echo(json.dumps({"topic": "/" + topic.strip("/"), "names": names, "time_s": times.tolist(),
                                       "values": rp.finite_or_none(values)}, allow_nan=False))
            else:
                typer.echo(",".join(["time_s", *names]))
                for t, row in zip(times.tolist(), rp.finite_or_none(values)):
                    typer.echo(",".join("" if x is None else repr(x) for x in [t, *row]))
            if not np.isfinite(values).all():
                warn(f"{topic}: {int((~np.isfinite(values)).sum())} value(s) are NaN or infinite; written as empty "
                     "cells (null in JSON)")
        if to_rrd is not None:
            rp.to_rrd(run, to_rrd)
            if not quiet:
                typer.echo(f"wrote {to_rrd} (open it with: rerun {to_rrd})")
        if topic is None and to_rrd is None:
            if as_json:
                typer.echo(json.dumps(rp.summary(run), indent=1, allow_nan=False))
            elif not quiet:
                _summary(run, rp, verbose)
    except rp.ReplayUsageError as exc:
        fail(str(exc), EXIT_USAGE)
    except rp.ReplayError as exc:
        message = str(exc)
        fail(message if message.startswith(str(log)) else f"{log}: {message}", EXIT_INPUT)
    except BrokenPipeError:
        raise
    except OSError as exc:
        fail(f"{exc.filename or log}: {exc.strerror or exc}", EXIT_INPUT)
    except (ValueError, KeyError, TypeError, AttributeError, IndexError, RecursionError, OverflowError) as exc:
        # an MCAP file that msc did not write: messages without the fields msc's records have
        what = " ".join(str(exc).split())[:200]
        fail(f"{log}: not an msc run log ({exc.__class__.__name__}: {what})", EXIT_INPUT)


def _summary(run, rp, verbose: bool = False) -> None:
    from rich.console import Console
    from rich.table import Table

    out = Console(soft_wrap=True)
    meta = run.metadata.get("msc.run", {})
    span = rp.time_range(run)
    out.print(f"[bold]{run.path}[/]  ({'complete' if run.complete else 'recovered, interrupted run'})", highlight=False)
    out.print(
        f"msc {meta.get('msc_version', '?')}, run {meta.get('run_id', '?')}, "
        f"plan {meta.get('plan_path', '-')} sha256 {meta.get('plan_sha256', '-')[:12]}, "
        f"{len(run.metadata.get('msc.inputs', {}))} input file(s), "
        f"simulation time {('-' if span is None else f'{span[0]:.6g} .. {span[1]:.6g} s')}",
        highlight=False,
    )
    stages = Table(title="Stages")
    for col in ("stage", "status", "wall s"):
        stages.add_column(col)
    for s in rp.stages(run):
        stages.add_row(s.name, s.status, _fmt_s(s.wall_s))
    out.print(stages)
    table = Table(title="Channels")
    for col in ("topic", "schema", "messages", "start s", "end s", "channels"):
        table.add_column(col, justify="right" if col in ("messages", "start s", "end s") else "left")
    for c in rp.channels(run):
        shown = c.names if verbose else (c.names or ())[:4]
        names = "" if not c.names else ", ".join(shown) + (f" (+{len(c.names) - 4})" if len(c.names) > len(shown) else "")
        table.add_row(c.topic, c.schema, str(c.count), _fmt_s(c.start_s), _fmt_s(c.end_s), names)
    out.print(table)
    if verbose:
        for path, sha in run.metadata.get("msc.inputs", {}).items():
            out.print(f"input {path}  sha256 {sha}", highlight=False)
