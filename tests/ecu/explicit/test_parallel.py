"""The box runners: every result once, and the work ``expand`` adds started as results come in."""

from __future__ import annotations

import itertools

from ecu.explicit import parallel


def node(path: str) -> str:
    return path


def children(path: str) -> list[tuple]:
    """A binary tree three levels deep below each root (the shape of a box partition)."""
    return [] if len(path) >= 4 else [(path + "L",), (path + "R",)]


EXPECTED = {r + "".join(s) for r in "ab" for n in range(4) for s in itertools.product("LR", repeat=n)}


def test_serial_runs_the_tree_first_in_first_out() -> None:
    out = list(parallel.serial(node, [("a",), ("b",)], children))
    assert set(out) == EXPECTED and len(out) == len(EXPECTED)
    assert out[:6] == ["a", "b", "aL", "aR", "bL", "bR"]  # level by level
    assert list(parallel.serial(node, [("a",), ("b",)])) == ["a", "b"]  # without expand: the map


def test_process_pool_runs_the_same_tree() -> None:
    with parallel.ProcessPool(2) as pool:
        out = list(pool(node, [("a",), ("b",)], children))
        plain = sorted(pool(node, [("a",), ("b",)]))
    assert sorted(out) == sorted(EXPECTED) and plain == ["a", "b"]
