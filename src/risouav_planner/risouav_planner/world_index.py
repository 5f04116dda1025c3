"""
A uniform xy grid over a world's pieces and triangles, and compiled LoS and inside queries.

Buildings stand on the ground, so a 2-D grid of cells (each listing the pieces whose AABB
overlaps it, with the highest roof and the lowest floor among them) is the index: a segment
visits the cells it crosses row by row, skips a cell it passes above (or below), and tests each
listed piece once. The grid only chooses candidates and is conservative (rows and columns
widened by a margin far above rounding); every decision is the exact test of world.py, the same
float operations in the same order: the closed slab test against the piece's AABB (final for
box pieces), then Cyrus-Beck clipping against its closed half-spaces. Compiled with numba
(world_kernels; no fastmath, so no fused multiply-adds: bit-for-bit the numpy arithmetic).

Open buildings and non-convex closed meshes (world.py) add a second item kind: their
triangles, listed after the pieces (item npieces + t is triangle t, with its AABB in boxes
like a piece's). A segment's LoS
test against a triangle is an AABB overlap widened by the same margin (so that the decision
is always the float test's, even where its rounding says hit just outside the triangle), then
the closed division-free Moller-Trumbore test (world_kernels._hits_triangle). The prism pieces
of open buildings are flagged los = False: containment only, never LoS (LoS is from the
triangles).
"""

import math

import numpy as np

CELL_FACTOR = 1.0   # cell side = CELL_FACTOR * sqrt(xy extent area / pieces): ~1 piece per cell
MAX_CELLS = 1 << 24  # memory bound on the grid (16M cells)


class PieceGrid:
    """
    Cells of side `cell` over the pieces' xy extent, in CSR form.

    start (nx * ny + 1,), items (K,): the pieces of cell c = i * ny + j are
    items[start[c]:start[c + 1]], and boxes (K, 6) their AABBs (lo, hi) in the same order, so
    that a cell's candidates are read from contiguous memory; top and bottom (nx * ny,): the
    highest hi z and lowest lo z of the cell's pieces (-inf / +inf for an empty cell).
    """

    def __init__(self, lo, hi, cell=None):
        lo = np.ascontiguousarray(lo, float).reshape(-1, 3)
        hi = np.ascontiguousarray(hi, float).reshape(-1, 3)
        p = len(lo)
        if p == 0:
            lo = hi = np.zeros((1, 3))
        self.origin = lo[:, :2].min(axis=0)
        span = np.maximum(hi[:, :2].max(axis=0) - self.origin, 1e-9)
        if cell is None:
            cell = CELL_FACTOR * math.sqrt(float(span[0] * span[1]) / max(p, 1))
        cell = max(float(cell), math.sqrt(float(span[0] * span[1]) / MAX_CELLS), 1e-6)
        self.cell = cell
        self.nx = int(span[0] // cell) + 1
        self.ny = int(span[1] // cell) + 1
        if p == 0:
            self.start = np.zeros(self.nx * self.ny + 1, np.int64)
            self.items = np.zeros(0, np.int64)
            self.boxes = np.zeros((0, 6))
            self.top = np.full(self.nx * self.ny, -np.inf)
            self.bottom = np.full(self.nx * self.ny, np.inf)
            return
        # the same index formula as the queries: monotone in x, so a point of a piece's AABB
        # always falls in a cell the piece is listed in
        i0, i1 = self._index(lo[:, 0], 0), self._index(hi[:, 0], 0)
        j0, j1 = self._index(lo[:, 1], 1), self._index(hi[:, 1], 1)
        wi, wj = i1 - i0 + 1, j1 - j0 + 1
        count = wi * wj
        piece = np.repeat(np.arange(p, dtype=np.int64), count)
        k = np.arange(int(count.sum()), dtype=np.int64) - np.repeat(np.cumsum(count) - count,
                                                                    count)
        wj_r = np.repeat(wj, count)
        cells = (np.repeat(i0, count) + k // wj_r) * self.ny + np.repeat(j0, count) + k % wj_r
        order = np.argsort(cells, kind='stable')
        cells, self.items = cells[order], piece[order]
        ncell = self.nx * self.ny
        self.start = np.zeros(ncell + 1, np.int64)
        np.cumsum(np.bincount(cells, minlength=ncell), out=self.start[1:])
        self.boxes = np.ascontiguousarray(np.hstack([lo[self.items], hi[self.items]]))
        self.top = np.full(ncell, -np.inf)
        np.maximum.at(self.top, cells, hi[self.items, 2])
        self.bottom = np.full(ncell, np.inf)
        np.minimum.at(self.bottom, cells, lo[self.items, 2])

    def _index(self, x, axis):
        n = self.nx if axis == 0 else self.ny
        return np.clip(np.floor((x - self.origin[axis]) / self.cell), 0, n - 1).astype(np.int64)


_NO_TRIANGLES = np.zeros((0, 3))


def segments_blocked(grid, a, b, normals, offsets, is_box, los=None, triangles=None):
    """
    Return blocked (N,) bool: the closed segment a -> b meets a LoS piece or a triangle.

    los: (P,) bool, pieces used for LoS (default all); triangles: (v0, e1, e2), each (T, 3),
    the grid's items npieces.. (default none). Without triangles the grid's items are pieces.
    """
    a = np.ascontiguousarray(a, float)
    b = np.ascontiguousarray(b, float)
    out = np.zeros(len(a), np.bool_)
    npieces = len(offsets)
    if los is None:
        los = np.ones(npieces, np.bool_)
    v0, e1, e2 = triangles if triangles is not None else (_NO_TRIANGLES,) * 3
    if len(a) and len(grid.items):
        _kernels()['segments'](a, b, grid.origin[0], grid.origin[1], grid.cell, grid.nx,
                               grid.ny, grid.start, grid.items, grid.boxes, grid.top,
                               grid.bottom, normals, offsets, is_box, los, npieces, v0, e1, e2,
                               out)
    return out


def points_inside(grid, p, normals, offsets):
    """Return inside (N,) bool: p lies in (or on) a convex piece (triangles are skipped)."""
    p = np.ascontiguousarray(p, float)
    out = np.zeros(len(p), np.bool_)
    if len(p) and len(grid.items):
        _kernels()['inside'](p, grid.origin[0], grid.origin[1], grid.cell, grid.nx, grid.ny,
                             grid.start, grid.items, normals, offsets, len(offsets), out)
    return out


def points_near(grid, p, r, is_box):
    """
    Classify points by their distance to the grid's items: (N,) int8.

    0: farther than r from every item's AABB (clear); 1: within r (closed) of a box piece,
    whose AABB is the solid, so not clear, exactly; 2: within r of some other item's AABB
    only (a convex piece that is not a box, or a triangle): the caller decides exactly.
    """
    p = np.ascontiguousarray(p, float)
    out = np.zeros(len(p), np.int8)
    if len(p) and len(grid.items):
        # the cell range is widened far above rounding, so an item within r is always visited
        margin = 1e-6 * (1.0 + float(np.abs(p[:, :2]).max()) + float(r))
        _kernels()['near'](p, float(r), margin, grid.origin[0], grid.origin[1], grid.cell,
                           grid.nx, grid.ny, grid.start, grid.items, grid.boxes, is_box,
                           len(is_box), out)
    return out


def _kernels():
    """Return the compiled kernels, imported on first use (numba takes ~0.7 s to import)."""
    from risouav_planner import world_kernels
    return {'segments': world_kernels.segments, 'inside': world_kernels.inside,
            'near': world_kernels.near}
