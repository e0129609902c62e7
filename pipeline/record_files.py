"""Opening the run folder's logs: ``RUN/run.rrd`` and ``RUN/run.mcap`` behind one recorder.

The backends are imported only when asked for, so ``--no-log`` never loads rerun or mcap.
"""

from __future__ import annotations

import hashlib
import os
import time
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from . import __version__
from .errors import Interrupted
from .record import NULL_RECORDER, FanoutRecorder

RRD_NAME = "run.rrd"
MCAP_NAME = "run.mcap"


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def new_run_id() -> str:
    """A run id: the .rrd's recording id, the MCAP's msc.run run_id and summary.json's run_id."""
    return uuid.uuid4().hex


def _relative(path: Path, base: Path | None) -> str:
    """``path`` relative to the run folder ``base`` (POSIX separators), so that a log names its inputs
    the same way on every machine; as given when no base is known."""
    if base is None:
        return Path(path).as_posix()
    return Path(os.path.relpath(Path(path).absolute(), Path(base).absolute())).as_posix()


def provenance(plan_path: Path | None, inputs: Sequence[Path], run_id: str | None = None,
               relative_to: Path | None = None) -> dict[str, dict[str, str]]:
    """Metadata records: ``msc.run`` (version, run id, plan path, text and sha256) and ``msc.inputs``
    (input path -> sha256), so a schedule can be traced back to its photos. Paths are relative to the
    run folder ``relative_to`` (the folder the logs are in), never absolute paths of this machine."""
    run = {
        "msc_version": __version__,
        "run_id": run_id or new_run_id(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    if plan_path is not None:
        plan_path = Path(plan_path)
        run["plan_path"] = _relative(plan_path, relative_to)
        run["plan_sha256"] = sha256_file(plan_path)
        run["plan_text"] = plan_path.read_text(encoding="utf-8", errors="replace")
    return {"msc.run": run, "msc.inputs": {_relative(Path(p), relative_to): sha256_file(p) for p in inputs}}


@contextmanager
def open_recorders(
    out_dir: Path,
    plan_path: Path | None = None,
    inputs: Sequence[Path] = (),
    rrd: bool = True,
    mcap: bool = True,
    name: str = "run",
    layout: str = "run",
    info: dict[str, dict[str, str]] | None = None,
    relative_to: Path | None = None,
    in_child: bool = False,
) -> Iterator[Any]:
    """Yield one recorder that writes ``out_dir/<name>.rrd`` and ``out_dir/<name>.mcap`` (either can be off).

    The plan text, its sha256 and every input file's sha256 are stored first (MCAP metadata, and a
    static markdown document ``metadata/...`` in rerun); ``info`` is a ``provenance(...)`` made by the
    caller (so that summary.json names the same run id), else it is made here with paths relative to
    ``relative_to``: the folder the logs end up in (default ``out_dir``; a staged run's final folder).
    ``layout`` picks the rerun blueprint (``run`` or ``reconstruct``). The recorder's
    ``provenance`` attribute holds the records. Both files are flushed and closed on every way out,
    including exceptions and KeyboardInterrupt (then an error closing them, e.g. a full disk, gives way
    to the exception that ended the run); a run stopped by a signal (Interrupted) keeps its MCAP and
    drops the .rrd it holds in memory (writing it could take seconds); with both off, yields
    ``NULL_RECORDER``. ``in_child``: the backends run in a second process (``record_process``: the
    same files, written on the other core; a backend's error is then raised by the closing, at the end
    of the block), or here when no process can be started.
    """
    out_dir = Path(out_dir)
    if not (rrd or mcap):
        yield NULL_RECORDER
        return
    if info is None:  # hashes first: a missing input fails early
        info = provenance(plan_path, inputs, relative_to=out_dir if relative_to is None else relative_to)
    out_dir.mkdir(parents=True, exist_ok=True)
    backends = {"out_dir": out_dir, "plan_path": plan_path, "rrd": rrd, "mcap": mcap, "name": name,
                "layout": layout, "info": info}
    recorder = None
    if in_child:
        from .child import ChildGone
        from .record_process import ChildRecorder

        try:
            recorder = ChildRecorder(backends)
        except ChildGone:  # no second process to be had: the logs are written here
            recorder = None
    if recorder is None:
        recorder = open_backends(**backends)
    try:
        yield recorder
    except BaseException as exc:
        try:  # stopped by a signal: end within 2 s, so the in-memory .rrd is dropped and the MCAP kept
            recorder.discard() if isinstance(exc, Interrupted) else recorder.close()
        except Exception:  # noqa: BLE001  (a full disk: the failed run's logs are lost with it, and its own error is the one to report)
            pass
        raise
    recorder.close()


def open_backends(out_dir: Path, plan_path: Path | None, rrd: bool, mcap: bool, name: str, layout: str,
                  info: dict[str, dict[str, str]]) -> FanoutRecorder:
    """The backends of ``open_recorders`` behind one FanoutRecorder, with the plan attached and the
    provenance records written; what opened is closed again when opening another fails."""
    fan = FanoutRecorder([])
    fan.provenance = info
    backends = fan.recorders  # filled in place, so a failure while opening still closes what opened
    try:
        if mcap:
            from .record_mcap import McapRecorder

            backends.append(McapRecorder(out_dir / f"{name}.mcap"))
            if plan_path is not None:
                backends[-1].attachment(Path(plan_path).name, Path(plan_path).read_bytes(), "application/yaml")
        if rrd:
            from .record_rerun import RerunRecorder

            backends.append(RerunRecorder(out_dir / f"{name}.rrd", recording_id=info["msc.run"]["run_id"],
                                          layout=layout))
        for record, data in info.items():
            fan.metadata(record, data)
    except BaseException:
        try:
            fan.close()
        except OSError:
            pass
        raise
    return fan
