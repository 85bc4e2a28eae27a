"""What a scenario file or an SSP archive describes: the system (components
and connections), the experiment and its timed events.  Both readers make
one of these; the execution runs it."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .settings import Event, Settings
from .structure import ComponentSpec


@dataclass
class Scenario:
    """What a scenario file describes."""

    path: Path | None
    components: list[ComponentSpec]
    connections: list[str]
    settings: Settings
    events: list[Event] = field(default_factory=list)
    plot: dict[str, str] = field(default_factory=dict)  # paper panel -> recorded signal
    description: str = ""
