"""A consistent global alignment of N maps from pairwise merges.

Accepted pairwise edges form a graph; Kruskal's algorithm on descending
confidence gives the maximum-confidence spanning forest. Every accepted edge
left out closes a cycle; if going round it misses by more than the tolerances,
one edge on it is wrong. A small miss is an edge refined a little off: the
weakest edge of that cycle is dropped and the forest rebuilt. A gross miss
(`ALIAS_ROT_RAD`, `ALIAS_TRANS_M`) means one edge laid a map onto a look-alike
place, and the maps cannot say which: the `loop` ring's half-turn alias
passes every pairwise check, and a majority does not tell either (in a world
with a half-turn symmetry, two alias edges of robots that started opposite
each other close a cycle with true ones, since two half turns cancel). So
every edge of that cycle is dropped; the maps meet again at the next
exchange, grown. Maps outside the reference's tree are left unmerged.
"""

from __future__ import annotations

from collections import deque
from typing import Mapping, Protocol, Sequence

import numpy as np

from cslam.merge import transform as tf

CYCLE_ROT_RAD = np.deg2rad(2.0)
CYCLE_TRANS_M = 0.2
# a cycle missing by more than this holds a look-alike edge: accepted true edges
# of simulated runs are within about 1 deg and 0.15 m of the truth (EXPERIMENTS.md,
# "Merges at every map exchange"), so a cycle of three stays well inside it
ALIAS_ROT_RAD = np.deg2rad(5.0)
ALIAS_TRANS_M = 0.5


class _Edge(Protocol):
    transform: np.ndarray
    confidence: float
    accepted: bool


def _forest(n: int, edges: list[tuple[int, int]], conf: Mapping[tuple[int, int], float]) -> list[tuple[int, int]]:
    parent = list(range(n))

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    tree = []
    for e in sorted(edges, key=lambda e: -conf[e]):
        ra, rb = root(e[0]), root(e[1])
        if ra != rb:
            parent[ra] = rb
            tree.append(e)
    return tree


def _poses(n: int, tree: list[tuple[int, int]], pairs: Mapping[tuple[int, int], _Edge], reference: int) -> tuple[list, list, list]:
    """Transforms into the reference frame along the tree (BFS), with each
    node's tree edge and the tree path (as edges) from the reference."""
    adj: dict[int, list[tuple[int, tuple[int, int]]]] = {k: [] for k in range(n)}
    for e in tree:
        adj[e[0]].append((e[1], e))
        adj[e[1]].append((e[0], e))
    to_ref: list = [None] * n
    via: list = [None] * n
    path: list = [None] * n
    to_ref[reference] = np.zeros(3)
    path[reference] = []
    queue = deque([reference])
    while queue:
        k = queue.popleft()
        for m, e in adj[k]:
            if to_ref[m] is not None:
                continue
            # pairs[(i, j)] takes j's frame into i's
            t_km = pairs[e].transform if e == (k, m) else tf.invert(pairs[e].transform)
            to_ref[m] = tf.compose(to_ref[k], t_km)
            via[m] = e
            path[m] = path[k] + [e]
            queue.append(m)
    return to_ref, via, path


def spanning_alignment(
    n: int,
    pairs: Mapping[tuple[int, int], _Edge],
    reference: int,
    centroids: Sequence[np.ndarray],
) -> tuple[list[np.ndarray | None], list[tuple[int, int] | None], list[tuple[int, int]]]:
    """Per map, its transform into the reference frame (None if unconnected),
    the tree edge that placed it, and the edges dropped as inconsistent.

    Args:
        pairs: {(i, j): result} with `transform` taking j's frame into i's.
        centroids: per map, a point of its frame (its occupied centroid) at
            which cycle closure errors are measured.
    """
    conf = {e: p.confidence for e, p in pairs.items()}
    accepted = [e for e, p in pairs.items() if p.accepted]
    dropped: list[tuple[int, int]] = []
    while True:
        tree = _forest(n, accepted, conf)
        to_ref, via, path = _poses(n, tree, pairs, reference)
        bad = None
        for e in accepted:
            i, j = e
            if e in tree or to_ref[i] is None or to_ref[j] is None:
                continue
            via_edge = tf.compose(to_ref[i], pairs[e].transform)
            rot_err, trans_err = tf.error(via_edge, to_ref[j], centroids[j])
            if rot_err > CYCLE_ROT_RAD or trans_err > CYCLE_TRANS_M:
                cycle = set(path[i]) ^ set(path[j])
                cycle.add(e)
                if rot_err > ALIAS_ROT_RAD or trans_err > ALIAS_TRANS_M:
                    bad = sorted(cycle, key=lambda c: conf[c])
                else:
                    bad = [min(cycle, key=lambda c: conf[c])]
                break
        if bad is None:
            return to_ref, via, dropped
        for c in bad:
            accepted.remove(c)
            dropped.append(c)
