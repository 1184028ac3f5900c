"""Small graph helpers shared by the planners and the traffic light."""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Mapping
from typing import TypeVar

Node = TypeVar("Node", bound=Hashable)


def find_cycle(successors: Mapping[Node, Iterable[Node]]) -> list[Node] | None:
    """A directed cycle ``[a, b, ..., a]`` if the graph has one, else None.

    Depth-first from the nodes in mapping order, successors in their given order, so the same graph
    always yields the same cycle (what a report of a deadlock or a circulation needs).
    """
    state: dict[Node, int] = {}  # 1 on the current path, 2 finished
    for root in successors:
        if root in state:
            continue
        path: list[Node] = [root]
        stack = [iter(successors.get(root, ()))]
        state[root] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                state[path.pop()] = 2
                stack.pop()
            elif state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            elif nxt not in state:
                state[nxt] = 1
                path.append(nxt)
                stack.append(iter(successors.get(nxt, ())))
    return None
