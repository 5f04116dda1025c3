"""
The compiled kernels of world_index on a PieceGrid: LoS, containment, nearness (clearance).

numba, without fastmath (no reassociation, no fused multiply-adds), so each test is the float
arithmetic of world.py's numpy version; cached on disk after the first compile (about 2 s).
Grid items below npieces are convex pieces, the others triangles of open buildings and of
non-convex meshes (item npieces + t is triangle t, given as v0, e1 = v1 - v0, e2 = v2 - v0).
"""

import math

from numba import njit
import numpy as np

jit = njit(cache=True, nogil=True)


@jit
def _cell_of(x, origin, cell, n):
    k = math.floor((x - origin) / cell)
    return 0 if k < 0 else (n - 1 if k > n - 1 else int(k))


@jit
def _slab(a, b, box):
    # the closed slab test against the AABB box = (lo, hi): t = (bound - a) / (b - a), so a
    # segment ending exactly on a face gives t = 1 exactly
    t0, t1 = 0.0, 1.0
    for k in range(3):
        d = b[k] - a[k]
        if d == 0.0:
            if a[k] < box[k] or a[k] > box[k + 3]:
                return False
            continue
        ta = (box[k] - a[k]) / d
        tb = (box[k + 3] - a[k]) / d
        t0 = max(t0, min(ta, tb))
        t1 = min(t1, max(ta, tb))
    return t0 <= t1


@jit
def _clip(n, c, a, b):
    # Cyrus-Beck against closed half-spaces n . x <= c; den = n.b - n.a (not n.(b - a)) so
    # that a segment ending on an axis-aligned wall gives t = 1 exactly
    enter, leave = -np.inf, np.inf
    for f in range(len(c)):
        na = n[f, 0] * a[0] + n[f, 1] * a[1] + n[f, 2] * a[2]
        nb = n[f, 0] * b[0] + n[f, 1] * b[1] + n[f, 2] * b[2]
        num = c[f] - na
        den = nb - na
        if den == 0.0:
            if num < 0.0:
                return False
        elif den < 0.0:
            enter = max(enter, num / den)
        else:
            leave = min(leave, num / den)
    return max(enter, 0.0) <= min(leave, 1.0)


@jit
def _hits_triangle(pa, pb, v0, e1, e2):
    # closed and division-free: u, v, t compared through their numerators against det, so
    # edges and vertices are hit exactly when the products are exact; det = 0 (a segment in
    # the triangle's plane) is left to the neighbouring faces and to containment
    d0, d1, d2 = pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]
    p0 = d1 * e2[2] - d2 * e2[1]
    p1 = d2 * e2[0] - d0 * e2[2]
    p2 = d0 * e2[1] - d1 * e2[0]
    det = (p0 * e1[0] + p1 * e1[1]) + p2 * e1[2]
    if det == 0.0:
        return False
    t0, t1, t2 = pa[0] - v0[0], pa[1] - v0[1], pa[2] - v0[2]
    q0 = t1 * e1[2] - t2 * e1[1]
    q1 = t2 * e1[0] - t0 * e1[2]
    q2 = t0 * e1[1] - t1 * e1[0]
    u = (t0 * p0 + t1 * p1) + t2 * p2
    v = (d0 * q0 + d1 * q1) + d2 * q2
    t = (q0 * e2[0] + q1 * e2[1]) + q2 * e2[2]
    if det < 0.0:       # the numpy version multiplies by sign(det): exact
        det, u, v, t = -det, -u, -v, -t
    return u >= 0.0 and v >= 0.0 and u + v <= det and t >= 0.0 and t <= det


@jit
def segments(a, b, ox, oy, cell, nx, ny, start, items, boxes, top, bottom, normals, offsets,
             is_box, los, npieces, v0, e1, e2, out):
    for s in range(len(a)):
        pa, pb = a[s], b[s]
        slo0, slo1, slo2 = min(pa[0], pb[0]), min(pa[1], pb[1]), min(pa[2], pb[2])
        shi0, shi1, shi2 = max(pa[0], pb[0]), max(pa[1], pb[1]), max(pa[2], pb[2])
        dx, dy, dz = pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]
        # margin far above the rounding of the row/column arithmetic below
        m = 1e-7 * (cell + abs(pa[0]) + abs(pa[1]) + abs(pa[2]) + abs(pb[0]) + abs(pb[1])
                    + abs(pb[2]))
        ylo, yhi = min(pa[1], pb[1]), max(pa[1], pb[1])
        j0 = _cell_of(ylo - m, oy, cell, ny)
        j1 = _cell_of(yhi + m, oy, cell, ny)
        blocked = False
        for jj in range(j1 - j0 + 1):
            j = j0 + jj if dy >= 0 else j1 - jj   # rows in order from a to b
            # the part of the segment in row j (widened by m), as a t interval
            if dy == 0.0:
                t0, t1 = 0.0, 1.0
            else:
                ta = (oy + j * cell - m - pa[1]) / dy
                tb = (oy + (j + 1) * cell + m - pa[1]) / dy
                t0, t1 = max(0.0, min(ta, tb)), min(1.0, max(ta, tb))
                if t0 > t1:
                    continue
            xa, xb = pa[0] + t0 * dx, pa[0] + t1 * dx
            i0 = _cell_of(min(xa, xb) - m, ox, cell, nx)
            i1 = _cell_of(max(xa, xb) + m, ox, cell, nx)
            for ii in range(i1 - i0 + 1):
                i = i0 + ii if dx >= 0 else i1 - ii
                c = i * ny + j
                if top[c] == -np.inf:
                    continue        # an empty cell
                # the part in this cell (widened by m): its z range against the cell's roofs
                u0, u1 = t0, t1
                if dx != 0.0:
                    ua = (ox + i * cell - m - pa[0]) / dx
                    ub = (ox + (i + 1) * cell + m - pa[0]) / dx
                    u0, u1 = max(u0, min(ua, ub)), min(u1, max(ua, ub))
                    if u0 > u1:
                        continue    # only the widened row and column meet here
                za, zb = pa[2] + u0 * dz, pa[2] + u1 * dz
                if min(za, zb) - m > top[c] or max(za, zb) + m < bottom[c]:
                    continue        # the segment passes above (or below) every piece here
                # a piece listed in several cells may be tested again: cheaper than marking
                for q in range(start[c], start[c + 1]):
                    piece = items[q]
                    bx = boxes[q]
                    if piece >= npieces:
                        # a triangle: AABB overlap widened by m (a rounded hit of the test just
                        # outside the triangle must still reach it), then the test itself
                        if (slo0 - m > bx[3] or shi0 + m < bx[0] or slo1 - m > bx[4]
                                or shi1 + m < bx[1] or slo2 - m > bx[5] or shi2 + m < bx[2]):
                            continue
                        tr = piece - npieces
                        if _hits_triangle(pa, pb, v0[tr], e1[tr], e2[tr]):
                            blocked = True
                            break
                        continue
                    if not los[piece] or not _slab(pa, pb, bx):
                        continue    # (the prism of an open building: inside only)
                    if is_box[piece] or _clip(normals[piece], offsets[piece], pa, pb):
                        blocked = True
                        break
                if blocked:
                    break
            if blocked:
                break
        out[s] = blocked


@jit
def inside(p, ox, oy, cell, nx, ny, start, items, normals, offsets, npieces, out):
    for s in range(len(p)):
        x = p[s]
        c = _cell_of(x[0], ox, cell, nx) * ny + _cell_of(x[1], oy, cell, ny)
        for q in range(start[c], start[c + 1]):
            piece = items[q]
            if piece >= npieces:
                break       # a cell lists its items in ascending order: triangles last
            n, off = normals[piece], offsets[piece]
            ok = True
            for f in range(len(off)):
                if n[f, 0] * x[0] + n[f, 1] * x[1] + n[f, 2] * x[2] > off[f]:
                    ok = False
                    break
            if ok:
                out[s] = True
                break


@jit
def near(p, r, margin, ox, oy, cell, nx, ny, start, items, boxes, is_box, npieces, out):
    # out: 0 = farther than r from every item's AABB, 1 = within r of a box piece (its AABB is
    # the solid: exact), 2 = within r of another item's AABB only (decided by the caller)
    r2 = r * r
    for s in range(len(p)):
        x = p[s]
        w = r + margin
        i0, i1 = _cell_of(x[0] - w, ox, cell, nx), _cell_of(x[0] + w, ox, cell, nx)
        j0, j1 = _cell_of(x[1] - w, oy, cell, ny), _cell_of(x[1] + w, oy, cell, ny)
        status = 0
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                c = i * ny + j
                for q in range(start[c], start[c + 1]):
                    bx = boxes[q]
                    d2 = 0.0
                    for k in range(3):
                        if x[k] < bx[k]:
                            d2 += (bx[k] - x[k]) * (bx[k] - x[k])
                        elif x[k] > bx[k + 3]:
                            d2 += (x[k] - bx[k + 3]) * (x[k] - bx[k + 3])
                    if d2 > r2:
                        continue
                    item = items[q]
                    if item < npieces and is_box[item]:
                        status = 1
                        break
                    status = 2
                if status == 1:
                    break
            if status == 1:
                break
        out[s] = status
