"""Dependency order of direct-feedthrough components, and algebraic loops.

Nodes are the outputs of the system.  An edge ``A.y -> B.z`` exists when
``A.y`` drives an input of ``B`` on which ``B.z`` depends (ModelStructure, or
declared in the scenario).  Feedthrough components are evaluated in the
order of this graph; a cycle is an algebraic loop, reported by its variables.
"""
from __future__ import annotations

from typing import Mapping, Sequence

from .structure import Connection, SystemStructureError


class AlgebraicLoopError(SystemStructureError):
    """The feedthrough graph has a cycle."""

    def __init__(self, loops: list[list[str]]) -> None:
        self.loops = loops
        text = "; ".join(" -> ".join(loop + [loop[0]]) for loop in loops)
        super().__init__(
            f"algebraic loop: {text}. Break it with a component without direct feedthrough, "
            f"or set experiment.algebraic_loops = \"iterate\" to solve it by fixed-point iteration"
        )


def feedthrough_graph(connections: Sequence[Connection],
                      deps: Mapping[str, Mapping[str, list[str]]]) -> dict[str, set[str]]:
    """``deps[comp][output] = inputs it depends on``; returns output -> outputs."""
    by_input: dict[tuple[str, str], str] = {(c.dst, c.dst_var): f"{c.src}.{c.src_var}"
                                            for c in connections}
    g: dict[str, set[str]] = {}
    for comp, outs in deps.items():
        for out, ins in outs.items():
            node = f"{comp}.{out}"
            g.setdefault(node, set())
            for i in ins:
                src = by_input.get((comp, i))
                if src is not None:
                    g.setdefault(src, set()).add(node)
    return g


def strongly_connected(g: Mapping[str, set[str]]) -> list[list[str]]:
    """Tarjan's algorithm, iterative; components in reverse topological order."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    counter = 0
    nodes = set(g) | {m for s in g.values() for m in s}
    for root in sorted(nodes):
        if root in index:
            continue
        work = [(root, iter(sorted(g.get(root, ()))))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(g.get(w, ())))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    out.append(comp[::-1])
    return out


def evaluation_order(connections: Sequence[Connection],
                     deps: Mapping[str, Mapping[str, list[str]]],
                     allow_loops: bool = False) -> tuple[list[str], list[list[str]]]:
    """Order in which to evaluate the feedthrough components (names), and
    the algebraic loops (lists of components).  Raises
    :class:`AlgebraicLoopError` on a loop unless ``allow_loops``."""
    g = feedthrough_graph(connections, deps)
    sccs = strongly_connected(g)
    loops = [c for c in sccs if len(c) > 1 or c[0] in g.get(c[0], ())]
    if loops and not allow_loops:
        raise AlgebraicLoopError(loops)
    ft = {comp for comp, outs in deps.items() if any(outs.values())}
    order: list[str] = []
    for scc in reversed(sccs):  # topological order
        for node in scc:
            comp = node.split(".", 1)[0]
            if comp in ft and comp not in order:
                order.append(comp)
    loop_comps = [sorted({n.split(".", 1)[0] for n in loop}) for loop in loops]
    return order, loop_comps
