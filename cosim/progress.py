"""The progress line of a long command (tqdm, on stderr): what is done, what
is left, the rate and an estimate of the time left.

It is shown only where someone watches it: a stream that is a terminal
(a log file or a pipe gets no bar and no carriage returns).  Lines a
command prints while a bar is up go through :func:`above`, which lifts
the bar, prints, and draws it again below.
"""
from __future__ import annotations

import sys
from contextlib import contextmanager
from typing import IO, TYPE_CHECKING, Any, Iterator

if TYPE_CHECKING:
    from tqdm import tqdm


def is_terminal(stream: IO[str] | None) -> bool:
    try:
        return stream is not None and stream.isatty()
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def progress_bar(total: int, what: str, unit: str, stream: IO[str] | None = None,
                 show: bool | None = None, **kw: Any) -> "tqdm":
    """A bar of ``total`` ``unit``s labelled ``what`` on ``stream``
    (default stderr); ``show`` None: only when the stream is a terminal.
    Use it as a context manager, or ``close()`` it."""
    from tqdm import tqdm

    stream = sys.stderr if stream is None else stream
    on = is_terminal(stream) if show is None else show
    return tqdm(total=total, desc=what, unit=unit, file=stream, disable=not on,
                dynamic_ncols=True, **kw)


@contextmanager
def above(bar: "tqdm | None") -> Iterator[None]:
    """Print (on stdout or stderr) above ``bar``: it is cleared for the
    block and drawn again after it."""
    if bar is None or bar.disable:
        yield
        return
    with bar.external_write_mode(file=sys.stdout):
        yield
