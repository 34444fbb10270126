"""Where numba caches the compiled kernels, and one line on screen when it compiles them.

A leaf: imported first by the package, before any module defines a compiled
function, and importing nothing of the package.

The kernels are declared with ``cache=True``. numba keeps that cache beside
the sources (``__pycache__``) or in the user's cache folder; in a read-only
install with no writable home neither exists, and numba would refuse to
define the functions at all. So, unless ``NUMBA_CACHE_DIR`` is set by the
user, when the package's folders cannot be written the cache goes to the
first writable of ``$XDG_CACHE_HOME/stickskid_ctrl`` (default
``~/.cache/stickskid_ctrl``) and a private folder in the temporary directory;
when there is none, caching is off (every process compiles again).

The first compilation in a process prints one line on stderr saying what
is happening, how long it takes and where the result is kept.
"""

import os
import sys
import tempfile
from pathlib import Path

import numba
from numba.core import config as _config
from numba.core import event as _event
from numba.core.dispatcher import Dispatcher

__all__ = ["CACHE", "cache_location"]

_PACKAGE = Path(__file__).resolve().parent
# folders holding compiled functions: their __pycache__ is numba's first choice
_SOURCES = ("model", "sim", "positioning")


def _writable(folder):
    """True when files can be created in `folder` (made if missing): tried, not guessed (root, read-only mounts)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
        return True
    except OSError:
        return False


def _private(folder):
    """`folder` if it is ours alone (made with mode 0700, owned by this user), else None."""
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = folder.stat()
    except OSError:
        return None
    if hasattr(os, "getuid") and (st.st_uid != os.getuid() or st.st_mode & 0o077):
        return None  # someone else's folder: never load compiled code from it
    return folder if _writable(folder) else None


def _choose():
    """('user', dir), ('in-tree', dir), ('redirected', dir) or ('off', None)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return "user", os.environ["NUMBA_CACHE_DIR"]
    if all(_writable(_PACKAGE / sub / "__pycache__") for sub in _SOURCES):
        return "in-tree", str(_PACKAGE)
    home = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    for folder in (Path(home) / "stickskid_ctrl", Path(tempfile.gettempdir()) / f"stickskid_ctrl-{uid}"):
        if _private(folder) is not None:
            return "redirected", str(folder)
    return "off", None


def _apply(kind, folder):
    if kind == "redirected":
        os.environ["NUMBA_CACHE_DIR"] = folder  # for processes started from this one
        _config.CACHE_DIR = folder  # numba reads it when each cached function is defined
    elif kind == "off":
        # no locator could hold the cache: leave every dispatcher without one (numba's default
        # without cache=True) instead of failing when the functions are defined
        Dispatcher.enable_caching = lambda self: None


#: How the compiled kernels are cached: ``(kind, folder)``, kind one of "user"
#: (``NUMBA_CACHE_DIR``), "in-tree" (``__pycache__`` beside the sources),
#: "redirected" (a writable folder of this user's) or "off".
CACHE = _choose()
_apply(*CACHE)


def cache_location() -> str:
    """Where the compiled kernels are kept, in words."""
    kind, folder = CACHE
    if kind == "off":
        return "not cached (no writable place: each process compiles again)"
    if kind == "in-tree":
        return "cached beside the sources (__pycache__)"
    return f"cached in {folder}"


class _FirstCompile(_event.Listener):
    """Prints one line when the first of the package's functions starts compiling, then leaves."""

    def on_start(self, event):
        disp = event.data.get("dispatcher") if isinstance(event.data, dict) else None
        module = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
        if module.startswith(__name__.rpartition(".")[0] + "."):
            sys.stderr.write(f"stickskid_ctrl: compiling the simulation kernels with numba {numba.__version__} "
                             f"(once, 20-60 s); {cache_location()}\n")
            sys.stderr.flush()
            _event.unregister("numba:compile", self)

    def on_end(self, event):
        pass


_event.register("numba:compile", _FirstCompile())
