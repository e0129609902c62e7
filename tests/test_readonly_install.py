"""A read-only install used by a user without a writable HOME: the compiled kernels still load (numba's
cache goes to a writable folder, pipeline/__init__.py) instead of failing with "no locator available"."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOBODY = 65534


def _read_only_copy(tmp_path: Path) -> Path:
    site = tmp_path / "site"
    shutil.copytree(ROOT / "pipeline", site / "pipeline", ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    for folder, dirs, files in os.walk(site):
        for name in files:
            os.chmod(Path(folder) / name, stat.S_IRUSR | stat.S_IRGRP | stat.S_IROTH)
        os.chmod(folder, stat.S_IRUSR | stat.S_IXUSR | stat.S_IRGRP | stat.S_IXGRP | stat.S_IROTH | stat.S_IXOTH)
    return site


def test_compiled_kernels_load_from_a_read_only_install_without_a_home(tmp_path):
    os.chmod(tmp_path, 0o777)
    site = _read_only_copy(tmp_path)
    scratch = tmp_path / "tmp"
    scratch.mkdir(mode=0o777)
    os.chmod(scratch, 0o777)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_"))}
    env.update(HOME="/nonexistent", TMPDIR=str(scratch), PYTHONPATH=str(site))
    command = [sys.executable, "-c", "import pipeline, pipeline.ancf.compiled, pipeline.integrate.steps; "
               "print(pipeline.NUMBA_CACHE_DIR)"]
    if os.geteuid() == 0:  # root writes anywhere: run as nobody, as a lab user would
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            pytest.skip("running as root without setpriv: cannot test as an unprivileged user")
        command = [setpriv, f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups"] + command
        probe = subprocess.run(command[:4] + [sys.executable, "-c", "pass"], env=env, capture_output=True)
        if probe.returncode != 0:
            pytest.skip(f"the interpreter {sys.executable} is not usable by an unprivileged user")
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "no locator" not in done.stderr
    folder = done.stdout.strip()  # TMPDIR, or /tmp when the unprivileged user cannot reach TMPDIR
    assert folder != "None" and Path(folder).is_dir() and "msc" in folder
