"""C-callable kernels of the 2-SM controller and the trajectory source.

See :mod:`plant.ckernels` for the calling convention and where they come
from (the native library, else numba: :mod:`controller.cfuncs`); without
either they are None.
"""
from __future__ import annotations

from typing import Any

from plant.ckernels import kernel

#: this package's kernels (:mod:`controller.cfuncs`), attributes of this module
KERNELS = ("controller_refresh", "controller_step", "trajectory_refresh")


def __getattr__(name: str) -> Any:
    if name in KERNELS:
        return kernel("controller", name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
