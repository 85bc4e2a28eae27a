"""Packages that import a name's module when the name is first used.

``__getattr__, __dir__ = lazy_names(globals(), WHERE)`` in a package's
``__init__`` serves each name of ``WHERE`` (name -> module, relative to the
package) from its module on first use, then keeps it in the package, so
that importing the package costs nothing its caller does not use."""
from __future__ import annotations

import importlib
from typing import Any, Callable


def lazy_names(namespace: dict[str, Any], where: dict[str, str]
               ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` of the package whose
    globals are ``namespace``, serving the names of ``where``."""
    package = namespace["__name__"]

    def __getattr__(name: str) -> Any:
        if name not in where:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(where[name], package), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(where))

    return __getattr__, __dir__
