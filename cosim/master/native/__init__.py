"""The master's compiled loop: the macro steps of a co-simulation run in C
(``loop.c``, compiled with gcc on first use, :mod:`.build`) from an op
program translated from the algorithm's program (:mod:`.program`), with the
master's integrator of model-exchange FMUs in C (``me.c``, :mod:`.me`).  The
execution keeps time, events, observers and errors between chunks of steps,
and runs the steps in Python where the compiled loop cannot
(:func:`python_loop_reason`)."""
from .build import library, unavailable
from .program import ENV, NativeLoop, python_loop_reason

__all__ = ["ENV", "NativeLoop", "library", "python_loop_reason", "unavailable"]
