"""A component in the loop: its exchange buffers, where its inputs come from,
and the raw FMI calls the algorithms make on it."""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import numpy as np

from ..fmi import Component, RealBuffer
from ..fmi.status import WARNING
from ..system.structure import ComponentSpec

#: the FMI function of each raw call that returns a status, by the call's
#: name (as :meth:`Slot.check` and ``Component.call_name`` take it)
CALLED = {"write": "SetReal", "read": "GetReal", "step": "DoStep"}

#: ``wrap(component, fmi_function, call) -> call``: how observers see FMU calls
CallWrapper = Callable[[str, str, Callable[..., int]], Callable[..., int]]


class Calls(NamedTuple):
    """The raw calls of one slot, as an algorithm makes them.  ``gather``
    copies the connected outputs into the input buffer (None when there is
    nothing to copy); ``write``/``read`` move the buffers in one FMI call
    (None when empty); ``step(t, h, 1)``.  All but ``gather`` return the FMI
    status."""

    slot: "Slot"
    gather: Callable[[], None] | None
    write: Callable[[], int] | None
    step: Callable[[float, float, int], int]
    read: Callable[[], int] | None


class Slot:
    """One component of the running system."""

    def __init__(self, comp: Component, spec: ComponentSpec) -> None:
        self.comp = comp
        self.spec = spec
        self.name = comp.name
        self.rate = int(spec.rate)
        self.in_names: list[str] = []
        self.out_names: list[str] = []
        self.inbuf: RealBuffer | None = None
        self.outbuf: RealBuffer | None = None
        # where the buffers' values sit in the system's value array
        self.out_offset = 0
        self.in_offset = 0
        self.held: dict[str, int] = {}  # recorded inputs nothing drives -> their offset
        self.links: list[tuple[Slot, Any, Any]] = []  # (source slot, its out index, my in index)
        self.sources: set[str] = set()  # names of the slots my inputs come from
        self.ft = False  # direct feedthrough: evaluated after every step
        self.override_set: dict[int, float] = {}  # input index -> value (timed events)
        self.override_add: dict[int, float] = {}  # input index -> bias

    def offset(self, name: str) -> int:
        """Where the value of output or input ``name`` sits in the system's value array."""
        if name in self.held:
            return self.held[name]
        if name in self.out_names:
            return self.out_offset + self.out_names.index(name)
        return self.in_offset + self.in_names.index(name)

    def gather(self) -> None:
        """Copy the connected outputs, then the events' values, into the inputs."""
        vals = self.inbuf.values
        for src, si, di in self.links:
            vals[di] = src.outbuf.values[si]
        if self.override_set:
            for i, v in self.override_set.items():
                vals[i] = v
        if self.override_add:
            for i, v in self.override_add.items():
                vals[i] += v

    def calls(self, wrap: CallWrapper | None = None) -> Calls:
        """The raw calls, each passed through ``wrap`` when given."""
        vals = self.inbuf.values
        links = [(src.outbuf.values, si, di) for (src, si, di) in self.links]
        gather: Callable[[], None] | None
        if self.override_set or self.override_add:
            gather = self.gather
        elif not links:
            gather = None
        elif len(links) == 1:
            (sv, si, di), = links

            def gather() -> None:
                vals[di] = sv[si]
        elif len(links) == 2:
            (sv1, si1, di1), (sv2, si2, di2) = links

            def gather() -> None:
                vals[di1] = sv1[si1]
                vals[di2] = sv2[si2]
        else:
            def gather() -> None:
                for sv, si, di in links:
                    vals[di] = sv[si]
        c = self.comp
        write = c.raw_writer(self.inbuf) if self.inbuf.n else None
        read = c.raw_reader(self.outbuf) if self.outbuf.n else None
        step = c.raw_stepper()
        if wrap is not None:
            write = wrap(self.name, c.call_name(CALLED["write"]), write) if write else None
            read = wrap(self.name, c.call_name(CALLED["read"]), read) if read else None
            step = wrap(self.name, c.call_name(CALLED["step"]), step)
        return Calls(self, gather, write, step, read)

    def check(self, status: int, what: str, t: float) -> None:
        """Raise the component's error for a failed call (discard or worse)."""
        if status > WARNING:
            raise self.comp.fail(self.comp.call_name(what), status, t)


def index(idx: list[int]) -> Any:
    """A slice when the indices are contiguous (faster than fancy indexing)."""
    if idx == list(range(idx[0], idx[0] + len(idx))):
        return slice(idx[0], idx[0] + len(idx))
    return np.array(idx)
