"""The Python loop's form of a macro step's program.

:func:`python_step` turns the actions an algorithm lists for a phase
(:meth:`~cosim.master.algorithm.Algorithm.program`) into one Python
function ``run(t_k, t_k+1)`` that makes their calls in order, each status
worse than warning raising the slot's error (:meth:`~cosim.master.slot.Slot.check`).
The function is written out as straight-line code once per phase, the
slots' raw calls bound as its globals: the steps of a Python run spend their
time in it, and so it has no loop over the actions, no unpacking and no test
of which action comes next, only the calls and their status checks.
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

from ..fmi.status import WARNING
from .slot import CALLED


def python_step(actions: Sequence[Any], algorithm: Any) -> Callable[[float, float], None]:
    """``run(t, t1)`` making ``actions`` with the raw calls of
    ``algorithm.calls`` (``Iterate``: ``algorithm.fixed_point``)."""
    scope: dict[str, Any] = {"WARNING": WARNING}
    lines = ["def run(t, t1):"]
    for i, a in enumerate(actions):
        lines += _lines(a, i, scope, algorithm)
    if len(lines) == 1:
        lines.append("    pass")
    exec(compile("\n".join(lines), "<macro step>", "exec"), scope)  # noqa: S102 - our own text
    return scope["run"]


def _lines(a: Any, i: int, scope: dict[str, Any], algorithm: Any) -> list[str]:
    """The code of action ``a``, the ``i``-th (its objects into ``scope``)."""
    if a.kind == "derive":
        scope[f"link{i}"], scope[f"delta{i}"] = a.link, a.delta
        return [f"    link{i}(t, delta{i})"]
    if a.kind == "iterate":
        scope[f"iterate{i}"] = algorithm.fixed_point(a)
        return [f"    iterate{i}(t1)"]
    if a.kind not in ("gather", "write", "read", "step"):
        raise ValueError(f"action {a.kind!r} of {a.slot.name} is not one the Python loop makes "
                         f"(gather, write, step, read, derive, iterate)")
    scope[f"call{i}"] = getattr(algorithm.calls[a.slot.name], a.kind)
    if a.kind == "gather":
        return [f"    call{i}()"]
    scope[f"slot{i}"] = a.slot
    if a.kind == "step":
        scope[f"h{i}"] = a.h
        call = f"call{i}(t, h{i}, 1)"
    else:
        call = f"call{i}()"
    when = "t1" if a.at_end else "t"
    return [f"    st = {call}",
            f"    if st > WARNING:",
            f"        slot{i}.check(st, {CALLED[a.kind]!r}, {when})"]
