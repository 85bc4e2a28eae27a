"""The project's on/off environment variables (``AUV_FMU_FAST``,
``AUV_NATIVE_LOOP``), read one way everywhere, FMUs included."""
from __future__ import annotations

import os
import sys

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
