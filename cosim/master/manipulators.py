"""Manipulators: what changes the system while it runs.

A :class:`Manipulator` (libcosim's and Ecos's word) is asked between macro
steps, in both loops alike, when it next acts (:attr:`Manipulator.next_time`)
and, at that step, applies its changes (:meth:`Manipulator.apply`): the
execution then lets the algorithm take the calls again when an input
changed, and evaluates the feedthrough components again when one of them
changed.  The steps between run without it.

:class:`TimedEvents` applies the scenario's ``[[events]]``: from ``time`` on,
an input is set to a value (replacing what its connection carries) or
biased by one (added to it), or a tunable parameter is set.  A parameter
event at the start time is set before initialization (where a fixed
parameter may still change).
"""
from __future__ import annotations

import abc
import math
from typing import Any, Mapping, Sequence

from ..fmi import Component
from ..system.settings import Event, Settings
from ..system.structure import Connection, SystemStructureError, VALUE_TYPES, got
from .slot import Slot


class Manipulator(abc.ABC):
    """What changes the running system between macro steps."""

    def inputs(self) -> list[tuple[str, str]]:
        """``(component, input)`` it may change: they get a place in the
        exchange (an input it sets holds its start value until then)."""
        return []

    def planned(self) -> bool:
        """Whether it changes anything in this run (after initialization
        the components exchange once more when one does)."""
        return True

    @property
    @abc.abstractmethod
    def next_time(self) -> float:
        """When it acts next (inf: never again); it is applied at the first
        macro step that starts at or after that time (within ``1e-9 h``)."""

    @abc.abstractmethod
    def apply(self, t: float) -> tuple[bool, bool]:
        """Make the changes due at ``t``: ``(an input changed, a feedthrough
        component changed)``.  An input is changed through its slot's
        ``override_set`` (a value in place of its connection's) or
        ``override_add`` (a bias)."""


class TimedEvents(Manipulator):
    """The scenario's timed events, checked against the FMUs once."""

    def __init__(self, events: Sequence[Event], slots: dict[str, Slot],
                 connections: Sequence[Connection], settings: Settings,
                 parameters: dict[str, dict[str, Any]]) -> None:
        """Checks every event; those that set a parameter at the start time
        go into ``parameters`` (set before initialization)."""
        self.slots = slots
        self.h = settings.step
        events = sorted(events, key=lambda e: e.time)
        comps = {n: s.comp for n, s in slots.items()}
        for ev in events:
            check_event(ev, comps, connections, settings)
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
        return [(ev.component, ev.variable) for ev in self.events
                if self.slots[ev.component].comp.variables[ev.variable].causality == "input"]

    def planned(self) -> bool:
        return bool(self.events)

    @property
    def next_time(self) -> float:
        """Time of the next event not yet applied (inf when none is left)."""
        return self.events[self._next].time if self._next < len(self.events) else math.inf

    def apply(self, t: float) -> tuple[bool, bool]:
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


def _label(ev: Event) -> str:
    """``event events[2] add plant.tau[1] at t = 12 s``: an event in messages."""
    what = ev.text or f"{ev.action} {ev.component}.{ev.variable}"
    return f"event {what} at t = {ev.time:.9g} s"


def check_event(ev: Event, comps: Mapping[str, Component], connections: Sequence[Connection],
                st: Settings) -> None:
    """What the event does must be possible: a variable of a component that
    can be changed from outside, a value of its type, at a time the run
    reaches.  (Also for a writer of the scenario, such as the SSP export.)"""
    key = ("events", ev.index) if ev.index is not None else None

    def bad(message: str) -> SystemStructureError:
        return SystemStructureError(f"{_label(ev)}: {message}", key)

    if ev.component not in comps:
        raise bad(f"no component {ev.component!r} (components: {', '.join(comps)})")
    comp = comps[ev.component]
    var = comp.variables.get(ev.variable)
    if var is None:
        raise bad(comp.unknown_variable_message(ev.variable))
    target = f"{ev.component}.{ev.variable}"
    if ev.action not in ("set", "add"):
        raise bad(f"action {ev.action!r} is unknown (set or add)")
    if ev.action == "add" and var.causality != "input":
        raise bad(f"add applies to inputs, {target} is a {var.causality}")
    if var.causality not in ("input", "parameter"):
        raise bad(f"{target} is a {var.causality}; only parameters and inputs can be changed")
    if var.causality == "parameter" and ev.time > st.start and var.variability != "tunable":
        raise bad(f"{target} is a {var.variability} parameter, which the FMU accepts only "
                  f"before initialization (an event at t = {st.start} sets it there)")
    if ev.action == "add" and not any(
            c.dst == ev.component and c.dst_var == ev.variable for c in connections):
        raise bad(f"add biases a connected input, and {target} is not connected; use set")
    if var.causality == "input" and var.type != "Real":
        raise bad(f"{target} is a {var.type} input; events set Real inputs only")
    test, what = VALUE_TYPES.get(var.type, (lambda v: True, ""))
    if not test(ev.value):
        raise bad(f"{target} is {var.type}: give {what}, {got(ev.value)}")
    last = st.start + (st.n_steps - 1) * st.step  # where the last macro step starts
    tol = 1e-9 * st.step
    if ev.time < st.start - tol:
        raise bad(f"the time is before the start ({st.start:.9g} s); an event at the start "
                  f"time acts from the first step (a parameter is set before initialization)")
    if ev.time > last + tol:
        raise bad(f"the run never gets there: an event acts at the first macro step that "
                  f"starts at or after its time, and the last starts at {last:.9g} s "
                  f"(stop = {st.stop:.9g} s); move it before, or run longer")
