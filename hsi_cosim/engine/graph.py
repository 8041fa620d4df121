"""Evaluation order of a co-simulation from its connections and ModelStructure.

Nodes are scalar variables; an edge runs from a connected output to the input
it feeds, and from an input to each output of the same FMU that depends on it
directly. A cycle in this graph is an algebraic loop. The instances are
ordered so that every instance comes after the instances whose outputs feed
its direct-feedthrough inputs (Kahn's algorithm, ties in scenario order).
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from hsi_cosim.engine.signals import Signal


@dataclass(frozen=True)
class Connection:
    """The output ``source`` feeds the input ``target`` (scalar signals)."""

    source: Signal
    target: Signal

    @property
    def src(self) -> str:
        return self.source.instance

    @property
    def dst(self) -> str:
        return self.target.instance


class AlgebraicLoopError(ValueError):
    """A cycle of direct feedthrough; the message lists the variables in the cycle."""


def find_variable_cycle(connections: Iterable[Connection],
                        dependencies: dict[str, dict[str, list[str]]]) -> list[Signal] | None:
    """A cycle of signals in the variable graph, or None."""
    succ: dict[Signal, list[Signal]] = {}
    for c in connections:
        succ.setdefault(c.source, []).append(c.target)
    for inst, deps in dependencies.items():
        for out, ins in deps.items():
            for x in ins:
                succ.setdefault(Signal(inst, x), []).append(Signal(inst, out))
    state: dict[Signal, int] = {}
    stack: list[Signal] = []

    def visit(node: Signal) -> list[Signal] | None:
        state[node] = 1
        stack.append(node)
        for nxt in succ.get(node, []):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in list(succ):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def feedthrough_inputs(dependencies: dict[str, list[str]]) -> set[str]:
    """Inputs of one FMU that some output depends on directly."""
    return {x for ins in dependencies.values() for x in ins}


def evaluation_order(instances: list[str], connections: list[Connection],
                     dependencies: dict[str, dict[str, list[str]]]) -> list[str]:
    """Order the instances for one Gauss-Seidel pass; raises AlgebraicLoopError."""
    cycle = find_variable_cycle(connections, dependencies)
    if cycle:
        raise AlgebraicLoopError("algebraic loop (a cycle of direct feedthrough): " + " -> ".join(map(str, cycle)))
    ft = {inst: feedthrough_inputs(dependencies.get(inst, {})) for inst in instances}
    preds: dict[str, set[str]] = {inst: set() for inst in instances}
    for c in connections:
        if c.target.variable in ft[c.dst] and c.src != c.dst:
            preds[c.dst].add(c.src)
    order: list[str] = []
    remaining = list(instances)
    while remaining:
        ready = [i for i in remaining if preds[i] <= set(order)]
        if not ready:
            raise AlgebraicLoopError(
                "the instances " + ", ".join(remaining) + " feed each other through direct feedthrough in a way "
                "that one evaluation per instance and step cannot order; split the FMUs or insert a delay")
        order.append(ready[0])
        remaining.remove(ready[0])
    return order
