"""Distances along the vessel centerlines (mm): the centerline graph and shortest paths.

Nodes are the centerline points; a branch's first point *is* its parent's origin point (one
node), so the branch points join the tree without zero-length edges. Edges are the polyline
segments. A query point is projected onto the nearest segment (not just the nearest point,
so the distance changes continuously as a wire tip advances), and the distance is

    min over the two ends e of the point's segment of  |q - e| + D_target(e)

where ``D_target`` (the graph distance from the target's own projection to every node) is
computed once per target with Dijkstra and cached. The graph is a tree, so this is the
true shortest path, not the first one a breadth-first search happens to find.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Mapping

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

_TARGET_CACHE_SIZE = 64


class CenterlineGraph:
    """Shortest paths along the centerlines of a branch tree (see the module docstring)."""

    def __init__(self, branches: Mapping[str, "object"]):
        order = _parents_first(branches)
        node_of: dict[str, np.ndarray] = {}
        points: list[np.ndarray] = []
        count = 0
        for name in order:
            b = branches[name]
            ids = np.empty(len(b.centerline), dtype=np.int64)
            start = 0
            if b.parent is not None:  # share the parent's node at the origin
                ids[0] = node_of[b.parent][b.origin]
                start = 1
            ids[start:] = np.arange(count, count + len(ids) - start)
            count += len(ids) - start
            points.append(b.centerline[start:])
            node_of[name] = ids
        self.points = np.concatenate(points)
        self.node_of = node_of

        a = np.concatenate([ids[:-1] for ids in node_of.values()])
        b = np.concatenate([ids[1:] for ids in node_of.values()])
        lengths = np.linalg.norm(self.points[b] - self.points[a], axis=1)
        keep = lengths > 1e-12  # coincident consecutive points carry no segment
        self.seg_a, self.seg_b, self.seg_len = a[keep], b[keep], lengths[keep]
        # Projection terms, expanded so that one query is one mat-vec and a few length-S
        # vector operations (numpy's per-call overhead dominates at this size): with
        # U = 2 (p - A).AB and t = clip(U / (2 |AB|^2), 0, 1), the squared distance minus
        # |p|^2 is  (|A|^2 - 2 A.p) + t (t |AB|^2 - U).
        self._A = self.points[self.seg_a]
        self._AB = self.points[self.seg_b] - self._A
        self._len2 = self.seg_len ** 2
        self._half_inv_len2 = 0.5 / self._len2
        self._S = len(self.seg_len)
        rows_u = np.column_stack([2.0 * self._AB, -2.0 * np.einsum("ij,ij->i", self._A, self._AB)])
        rows_q = np.column_stack([-2.0 * self._A, np.einsum("ij,ij->i", self._A, self._A)])
        self._M = np.ascontiguousarray(np.vstack([rows_u, rows_q]))
        self._p1 = np.ones(4)
        n = len(self.points)
        self.adjacency = coo_matrix((self.seg_len, (self.seg_a, self.seg_b)),
                                    shape=(n, n)).tocsr()
        self._targets: OrderedDict[bytes, tuple] = OrderedDict()

    # ------------------------------------------------------------------ projection
    def project(self, point) -> tuple[int, float]:
        """(segment index, fraction t in [0, 1]) of the closest point on the centerlines."""
        p1 = self._p1
        p1[:3] = point
        w = self._M.dot(p1)
        U, q = w[:self._S], w[self._S:]
        t = U * self._half_inv_len2
        np.maximum(t, 0.0, out=t)  # np.clip costs several times this pair at this size
        np.minimum(t, 1.0, out=t)
        v = t * self._len2
        v -= U
        v *= t
        v += q
        s = int(v.argmin())
        return s, float(t[s])

    def projected_point(self, point) -> np.ndarray:
        s, t = self.project(point)
        return self._A[s] + t * self._AB[s]

    # ------------------------------------------------------------------ distances
    def _target(self, target) -> tuple:
        """(segment, t, distances (2, N) from the segment's two ends, predecessors)."""
        key = np.asarray(target, dtype=float).tobytes()
        hit = self._targets.get(key)
        if hit is not None:
            self._targets.move_to_end(key)
            return hit
        s, t = self.project(target)
        ends = [self.seg_a[s], self.seg_b[s]]
        dist, pred = dijkstra(self.adjacency, directed=False, indices=ends,
                              return_predecessors=True)
        # Distance from the target's projection to each node, via either end of its segment.
        offsets = np.array([t, 1.0 - t]) * self.seg_len[s]
        via = dist + offsets[:, None]
        hit = (s, t, np.min(via, axis=0), np.argmin(via, axis=0), pred)
        self._targets[key] = hit
        if len(self._targets) > _TARGET_CACHE_SIZE:
            self._targets.popitem(last=False)
        return hit

    def path_length(self, point, target) -> float:
        """Distance in mm along the centerlines between the projections of the two points."""
        s_t, t_t, dist, _, _ = self._target(target)
        s, t = self.project(point)
        length = self.seg_len[s]
        if s == s_t:
            return float(abs(t - t_t) * length)
        return float(min(dist[self.seg_a[s]] + t * length,
                         dist[self.seg_b[s]] + (1.0 - t) * length))

    def path(self, point, target) -> np.ndarray:
        """The shortest path as a polyline (K, 3) in mm, from point's to target's projection."""
        s_t, t_t, dist, via, pred = self._target(target)
        s, t = self.project(point)
        start = self._A[s] + t * self._AB[s]
        goal = self._A[s_t] + t_t * self._AB[s_t]
        if s == s_t:
            return np.array([start, goal])
        length = self.seg_len[s]
        na, nb = self.seg_a[s], self.seg_b[s]
        node = na if dist[na] + t * length <= dist[nb] + (1 - t) * length else nb
        k = via[node]  # which end of the target's segment this node is reached through
        chain = []
        while node >= 0:
            chain.append(node)
            node = pred[k, node]
        return np.vstack([start, self.points[chain], goal])


def _parents_first(branches: Mapping[str, "object"]) -> list[str]:
    """Branch names ordered so that every parent comes before its children."""
    order, placed = [], set()
    pending = list(branches)
    while pending:
        progressed = False
        for name in list(pending):
            parent = branches[name].parent
            if parent is None or parent in placed:
                order.append(name)
                placed.add(name)
                pending.remove(name)
                progressed = True
        if not progressed:
            raise ValueError(f"branches {pending} do not connect to the root")
    return order
