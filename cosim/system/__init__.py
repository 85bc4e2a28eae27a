"""System structure: components, connections, experiment settings, timed
events, and the dependency order of feedthrough components."""
from .description import Scenario
from .graph import AlgebraicLoopError, evaluation_order
from .settings import ALGORITHMS, Event, Settings
from .structure import (
    ComponentSpec, Connection, SystemStructureError, expand_connections, expand_values,
    parse_connection, vector_elements,
)

__all__ = ["Scenario", "AlgebraicLoopError", "evaluation_order", "ALGORITHMS", "Event",
           "Settings", "ComponentSpec", "Connection", "SystemStructureError",
           "expand_connections", "expand_values", "parse_connection", "vector_elements"]
