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


def path_problem(exc: OSError) -> str:
    """What is wrong with a path the system refused (``exc``), in words."""
    import errno

    if exc.errno == errno.ENAMETOOLONG:
        return "a name in it is longer than the file system allows (255 bytes at most)"
    if exc.errno == errno.ELOOP:
        return "it is a loop of symbolic links"
    return exc.strerror or str(exc)


def short_path(path: object) -> str:
    """``path`` for a message: whole up to 80 characters, else its ends."""
    text = str(path)
    return text if len(text) <= 80 else f"{text[:40]}...{text[-30:]} ({len(text)} characters)"
