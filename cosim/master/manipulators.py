"""Manipulators: what the scenario changes while the system runs.

:class:`TimedEvents` applies the scenario's ``[[events]]``: from ``time`` on,
an input is set to a value (replacing what its connection carries) or
biased by one (added to it), or a tunable parameter is set.  A parameter
event at the start time is set before initialization (where a fixed
parameter may still change).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

from ..system.settings import Event, Settings
from ..system.structure import Connection, SystemStructureError
from .slot import Slot


class TimedEvents:
    """The scenario's timed events, checked against the FMUs once."""

    def __init__(self, events: Sequence[Event], slots: dict[str, Slot],
                 connections: Sequence[Connection], settings: Settings,
                 parameters: dict[str, dict[str, Any]]) -> None:
        """Checks every event; those that set a parameter at the start time
        go into ``parameters`` (set before initialization)."""
        self.slots = slots
        self.h = settings.step
        events = sorted(events, key=lambda e: e.time)
        for ev in events:
            _check(ev, slots, connections, settings)
        for ev in events:
            var = slots[ev.component].comp.variables[ev.variable]
            if var.causality == "parameter" and ev.time <= settings.start:
                parameters[ev.component][ev.variable] = ev.value
        self.events = [ev for ev in events
                       if not (ev.time <= settings.start and
                               slots[ev.component].comp.variables[ev.variable].causality
                               == "parameter")]
        self._next = 0

    def inputs(self) -> list[tuple[str, str]]:
        """``(component, input)`` that events change (they need an input buffer)."""
        return [(ev.component, ev.variable) for ev in self.events
                if self.slots[ev.component].comp.variables[ev.variable].causality == "input"]

    @property
    def next_time(self) -> float:
        """Time of the next event not yet applied (inf when none is left)."""
        return self.events[self._next].time if self._next < len(self.events) else math.inf

    def apply(self, t: float) -> tuple[bool, bool]:
        """Apply the events due at ``t``: ``(an input changed, a feedthrough
        component changed)``."""
        inputs = feedthrough = False
        while self._next < len(self.events) and self.events[self._next].time <= t + 1e-9 * self.h:
            ev = self.events[self._next]
            self._next += 1
            s = self.slots[ev.component]
            var = s.comp.variables[ev.variable]
            if var.causality == "input":
                i = s.in_names.index(ev.variable)
                (s.override_set if ev.action == "set" else s.override_add)[i] = float(ev.value)
                inputs = True
            else:
                s.comp.time = ev.time
                s.comp.set_value(ev.variable, ev.value)
            feedthrough = feedthrough or s.ft
        return inputs, feedthrough


def _check(ev: Event, slots: dict[str, Slot], connections: Sequence[Connection],
           st: Settings) -> None:
    if ev.component not in slots:
        raise SystemStructureError(
            f"event {ev.text or ev.variable}: no component {ev.component!r} "
            f"(components: {', '.join(slots)})")
    comp = slots[ev.component].comp
    var = comp.variables.get(ev.variable)
    if var is None:
        raise SystemStructureError(f"event at t = {ev.time}: "
                                   + comp.unknown_variable_message(ev.variable))
    if ev.action == "add" and var.causality != "input":
        raise SystemStructureError(
            f"event at t = {ev.time}: add applies to inputs, {ev.component}."
            f"{ev.variable} is a {var.causality}")
    if ev.action not in ("set", "add"):
        raise SystemStructureError(f"event at t = {ev.time}: action {ev.action!r} is "
                                   f"unknown (set or add)")
    if var.causality not in ("input", "parameter"):
        raise SystemStructureError(
            f"event at t = {ev.time}: {ev.component}.{ev.variable} is a {var.causality}; "
            f"only parameters and inputs can be changed")
    if var.causality == "parameter" and ev.time > st.start and var.variability != "tunable":
        raise SystemStructureError(
            f"event at t = {ev.time}: {ev.component}.{ev.variable} is a "
            f"{var.variability} parameter, which the FMU accepts only before "
            f"initialization (an event at t = {st.start} sets it there)")
    if ev.action == "add" and not any(
            c.dst == ev.component and c.dst_var == ev.variable for c in connections):
        raise SystemStructureError(
            f"event at t = {ev.time}: add biases a connected input, and "
            f"{ev.component}.{ev.variable} is not connected; use set")
