"""FMI status codes by name (FMI 2.0 ``fmi2Status``, FMI 3.0 ``fmi3Status``:
the same numbers for the same meanings)."""
from __future__ import annotations

OK = 0
WARNING = 1
DISCARD = 2
ERROR = 3
FATAL = 4
PENDING = 5  # FMI 2.0 only (asynchronous doStep)

NAMES = ("ok", "warning", "discard", "error", "fatal", "pending")


def name(status: int) -> str:
    """``"error"`` for 3; the number itself if it is not a status."""
    return NAMES[status] if 0 <= status < len(NAMES) else str(status)


def failed(status: int) -> bool:
    """True when the call did not do what was asked (discard or worse)."""
    return status > WARNING
