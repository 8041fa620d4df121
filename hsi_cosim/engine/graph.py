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
    """A cycle of signals in the variable graph, or None.

    Outputs of one instance that share their list of inputs reach it through one hub node (inputs -> hub ->
    outputs), so a swarm whose n outputs each depend on its n inputs costs O(n) edges, not O(n^2). Hubs
    carry no signal and are left out of the cycle returned.
    """
    succ: dict[object, list[object]] = {}
    for c in connections:
        succ.setdefault(c.source, []).append(c.target)
    for inst, deps in dependencies.items():
        hubs: dict[tuple[str, ...], tuple[str, int]] = {}
        seen: dict[int, tuple[str, int]] = {}  # by list object: one tuple() per list, not per output
        for out, ins in deps.items():
            if not ins:
                continue
            hub = seen.get(id(ins))
            if hub is None:
                key = tuple(ins)
                hub = hubs.get(key)
                if hub is None:
                    hub = hubs[key] = (inst, len(hubs))
                    for x in ins:
                        succ.setdefault(Signal(inst, x), []).append(hub)
                seen[id(ins)] = hub
            succ.setdefault(hub, []).append(Signal(inst, out))
    cycle = _cycle(succ)
    return None if cycle is None else [node for node in cycle if isinstance(node, Signal)]


def _cycle(succ: dict[object, list[object]]) -> list[object] | None:
    """A cycle of a directed graph (depth first, iterative: a long chain does not reach the recursion limit)."""
    state: dict[object, int] = {}
    for root in list(succ):
        if root in state:
            continue
        state[root] = 1
        path, its = [root], [iter(succ.get(root, ()))]
        while its:
            nxt = next(its[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                its.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            elif nxt not in state:
                state[nxt] = 1
                path.append(nxt)
                its.append(iter(succ.get(nxt, ())))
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
