"""The master's compiled loop: the macro steps of a co-simulation run in C
(``loop.c``, compiled with gcc on first use, :mod:`.build`) from an op
program translated from the algorithm's program (:mod:`.program`), with the
master's integrator of model-exchange FMUs in C (``me.c``, :mod:`.me`).  The
execution keeps time, events, observers and errors between chunks of steps,
and runs the steps in Python where the compiled loop cannot
(:func:`python_loop_reason`)."""
from __future__ import annotations

from typing import TYPE_CHECKING

from ...lazy import lazy_names

#: each public name and the module that defines it, imported when the name is
#: first used: the library (:mod:`.build`) and the
#: CSV formatter (:mod:`.csvtext`) load without the FMI layer the loop drives
_WHERE = {
    "ENV": ".build", "library": ".build", "unavailable": ".build",
    "NativeLoop": ".program", "python_loop_reason": ".program",
}
__all__ = list(_WHERE)

if TYPE_CHECKING:  # the same names, for readers, checkers and the API pages
    from .build import ENV, library, unavailable
    from .program import NativeLoop, python_loop_reason

__getattr__, __dir__ = lazy_names(globals(), _WHERE)
