"""The ``auv-cosim`` command line (``auv-cosim --help``)."""
from .main import build_parser, main

__all__ = ["build_parser", "main"]
