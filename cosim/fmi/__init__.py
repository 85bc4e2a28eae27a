"""FMU components: one FMU instance behind one small interface, whatever its
FMI version (2.0, 3.0) and interface (co-simulation, model exchange).  The
only part of the project that talks to fmpy."""
from . import status
from .component import (Component, ComponentError, DerivativeBuffer, FunctionTable, RealBuffer,
                        Transfer, Variable, model_description, summarise)
from .load import load_component

__all__ = ["Component", "ComponentError", "DerivativeBuffer", "FunctionTable", "RealBuffer",
           "Transfer", "Variable", "load_component", "model_description", "summarise", "status"]
