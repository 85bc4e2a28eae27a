"""The ``--set name=value`` overrides as the command line gives them, and
the error of a scenario that cannot be used as written (the reader's and
theirs): importable without the reader and the system it builds, for the
monolithic reference."""
from __future__ import annotations

import json
from typing import Any, Sequence

from ..errors import CosimError


class ScenarioError(CosimError):
    """A scenario file that cannot be used as written."""


def parse_value(text: str) -> Any:
    """A ``--set`` value: JSON (numbers, lists, true/false, quoted strings), else the text."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_sets(items: Sequence[str]) -> dict[str, Any]:
    """``["controller.a=1500", "plant.solver=rk4"]`` -> ``{"controller.a": 1500, ...}``."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ScenarioError(
                f"--set {item!r}: expected name=value, e.g. controller.a=1500 or experiment.stop=5")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out
