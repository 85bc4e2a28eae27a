"""A Griffe extension for the API reference (mkdocs.yml): docstrings are
written for Sphinx's eye (``code``, :func:`roles`, ``>>>`` examples); here
the ``>>>`` examples are shown as Python code, not read as Markdown (where
``res["plant.r"][-1]`` would be a link to a reference ``-1``), and a role
is shown as the code it names."""
from __future__ import annotations

import re
from typing import Any

import griffe

_EXAMPLE = re.compile(r"(?m)^(?P<indent>[ \t]*)>>> .*(?:\n(?P=indent)(?:>>> |\.\.\. ).*)*")
_ROLE = re.compile(r":(?:class|func|meth|mod|data|attr|exc|obj):`~?([^`]+)`")


def markdown(text: str) -> str:
    """``text`` with each run of ``>>>`` lines in a ``pycon`` fence and each
    role as inline code."""
    text = _EXAMPLE.sub(lambda m: f"{m['indent']}```pycon\n{m[0]}\n{m['indent']}```", text)
    return _ROLE.sub(r"`\1`", text)


class SphinxMarkup(griffe.Extension):
    def on_instance(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None:
            obj.docstring.value = markdown(obj.docstring.value)
