"""The one base class of every error this package raises for a user's input or
an FMU's fault.  The command line turns a :class:`CosimError` (and the
physics' own :class:`plant.parameters.ParameterError`) into an ``error:``
line and exit code 2; anything else is a bug and keeps its traceback."""
from __future__ import annotations


class CosimError(Exception):
    """A scenario, system, FMU, SSP file, study or campaign that cannot be used
    as given; the message says what, where and what to do."""


class ArgumentError(CosimError, TypeError):
    """A function of the package's Python API given an argument of the wrong
    kind (also a ``TypeError``, as Python's own would be)."""
