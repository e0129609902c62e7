"""msc: motion and shape control of soft robots (Eldeeb, Zhang & Shabana 2021)."""

import os as _os

__version__ = "0.1.0"

#: Packages of pipeline that hold compiled (numba, cache=True) kernels.
_COMPILED_PACKAGES = ("ancf", "integrate")


def _numba_cache_dir() -> str | None:
    """A writable folder for numba's cache when msc's own folders are not writable (a read-only install),
    set as NUMBA_CACHE_DIR before numba is imported; None when numba's default (__pycache__ beside each
    module) works or the user chose a folder.

    Without it, every compiled kernel fails at import with "cannot cache function: no locator available"
    for a user who can write neither the install nor a HOME. Tried in order: $XDG_CACHE_HOME/msc/numba,
    ~/.cache/msc/numba, <temp>/msc-numba-<uid>.
    """
    if _os.environ.get("NUMBA_CACHE_DIR"):
        return None
    here = _os.path.dirname(_os.path.abspath(__file__))

    def writable(folder: str) -> bool:
        cache = _os.path.join(folder, "__pycache__")
        return _os.access(cache if _os.path.isdir(cache) else folder, _os.W_OK)

    if all(writable(_os.path.join(here, p)) for p in _COMPILED_PACKAGES):
        return None
    import tempfile

    uid = getattr(_os, "getuid", lambda: "user")()
    candidates = [_os.path.join(b, "msc", "numba") for b in (_os.environ.get("XDG_CACHE_HOME"),
                                                            _os.path.join(_os.path.expanduser("~"), ".cache")) if b]
    candidates.append(_os.path.join(tempfile.gettempdir(), f"msc-numba-{uid}"))
    for folder in candidates:
        try:
            _os.makedirs(folder, exist_ok=True)
        except OSError:
            continue
        if _os.access(folder, _os.W_OK):
            _os.environ["NUMBA_CACHE_DIR"] = folder
            return folder
    return None


NUMBA_CACHE_DIR = _numba_cache_dir()
