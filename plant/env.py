"""The project's environment, read one way everywhere, FMUs included: its
on/off variables (``AUV_FMU_FAST``, ``AUV_NATIVE_LOOP``) and where its caches
go (``$XDG_CACHE_HOME``, else ``~/.cache``; a temporary folder where that
cannot be written)."""
from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

ON = ("1", "true", "yes", "on")
OFF = ("0", "false", "no", "off")
_warned: set[str] = set()


def flag(name: str, default: bool = True) -> bool:
    """``$name`` as a switch: ``1``/``true``/``yes``/``on`` or
    ``0``/``false``/``no``/``off`` (any case, spaces ignored); unset or empty:
    ``default``.  Any other value keeps ``default``, with one line on
    standard error naming the variable and the spellings it takes."""
    raw = os.environ.get(name)
    value = (raw or "").strip().lower()
    if not value:
        return default
    if value in ON:
        return True
    if value in OFF:
        return False
    if name not in _warned:
        _warned.add(name)
        print(f"warning: {name}={raw!r} is not a switch (take {'/'.join(ON)} or "
              f"{'/'.join(OFF)}); it is left {'on' if default else 'off'}", file=sys.stderr)
    return default


def cache_home() -> Path:
    """``$XDG_CACHE_HOME``, else ``~/.cache``: the base of the caches."""
    return Path(os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"),
                                                               ".cache"))


def cache_folder(path: Path, what: str, variable: str) -> Path:
    """``path`` made, if it can be written; else a private temporary folder,
    removed at exit, with one line on standard error naming ``what`` is
    cached there and the ``variable`` that moves it."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        if os.access(path, os.W_OK):
            return path
        why = "not writable"
    except OSError as exc:
        why = exc.strerror or str(exc)
    private = Path(tempfile.mkdtemp(prefix=f"{path.parent.name}-"))  # auv2sm-numba-...
    atexit.register(shutil.rmtree, private, ignore_errors=True)
    print(f"warning: {what} cannot be cached in {path} ({why}); they are kept in a temporary "
          f"folder for this process (set {variable} to a writable folder to keep them)",
          file=sys.stderr)
    return private
