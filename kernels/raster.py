"""Triangle rasterisation into a Z-map (SPEC 2.3).

Algorithm: the work is split into (triangle, image row) items so that one
large triangle does not serialise on one thread. Each item scans the pixel
centres of its row inside the triangle's bounding box, tests them with edge
functions evaluated in float64, and writes the triangle's height there with
``ti.atomic_max`` (the highest surface point on the ray through the centre,
i.e. the first hit of a ray cast along -Z). The result does not depend on
thread order.

Fill rule: an edge function is always evaluated with the edge's vertices in
ascending index order and its sign flipped as needed, so the two triangles
that share an edge compute bit-identical values of opposite sign; a centre
exactly on a shared edge is given to one of them by a top-left rule, so
there are no holes and no double hits.

Precision: edge functions and heights in float64, heights stored as
float32. Checked on x64 (CPU); CUDA uses the same code (float64 there too).
"""

import taichi as ti

NEG_INF = -3.0e38


@ti.func
def _edge(ax: ti.f64, ay: ti.f64, bx: ti.f64, by: ti.f64, px: ti.f64, py: ti.f64) -> ti.f64:
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


@ti.func
def _edge_canon(
    verts: ti.template(), ia: ti.i32, ib: ti.i32, px: ti.f64, py: ti.f64
) -> ti.f64:
    """Edge function of (a -> b) at p, computed in ascending vertex order."""
    lo = ti.min(ia, ib)
    hi = ti.max(ia, ib)
    e = _edge(verts[lo, 0], verts[lo, 1], verts[hi, 0], verts[hi, 1], px, py)
    if ia > ib:
        e = -e
    return e


@ti.func
def _owns(e: ti.f64, dx: ti.f64, dy: ti.f64) -> ti.i32:
    """Top-left rule for a CCW triangle: inside if e > 0, or e == 0 on a top or left edge.

    (dx, dy) is the edge direction in canonical order times its sign, i.e. the
    direction a -> b of the CCW edge.
    """
    inside = 0
    if e > 0.0:
        inside = 1
    elif e == 0.0:
        # top edge: horizontal, going left (dx < 0) ; left edge: going down (dy < 0)
        if (dy == 0.0 and dx < 0.0) or dy < 0.0:
            inside = 1
    return inside


@ti.kernel
def row_counts(
    verts: ti.types.ndarray(dtype=ti.f64, ndim=2),
    faces: ti.types.ndarray(dtype=ti.i32, ndim=2),
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    height: ti.i32,
    rows: ti.types.ndarray(dtype=ti.i32, ndim=1),
    first_row: ti.types.ndarray(dtype=ti.i32, ndim=1),
):
    """Rows of pixel centres each triangle's bounding box spans (0 if none)."""
    for f in range(faces.shape[0]):
        ymin = ti.min(verts[faces[f, 0], 1], verts[faces[f, 1], 1], verts[faces[f, 2], 1])
        ymax = ti.max(verts[faces[f, 0], 1], verts[faces[f, 1], 1], verts[faces[f, 2], 1])
        r0 = ti.max(0, ti.cast(ti.ceil((ymin - y0) * res - 0.5), ti.i32))
        r1 = ti.min(height - 1, ti.cast(ti.floor((ymax - y0) * res - 0.5), ti.i32))
        n = r1 - r0 + 1
        if n < 0:
            n = 0
        rows[f] = n
        first_row[f] = r0


@ti.kernel
def rasterise(
    verts: ti.types.ndarray(dtype=ti.f64, ndim=2),
    faces: ti.types.ndarray(dtype=ti.i32, ndim=2),
    item_face: ti.types.ndarray(dtype=ti.i32, ndim=1),
    item_row: ti.types.ndarray(dtype=ti.i32, ndim=1),
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    zmap: ti.types.ndarray(dtype=ti.f32, ndim=2),
):
    """Atomic-max the height of each (triangle, row) item's covered pixel centres into zmap.

    zmap must be filled with NEG_INF first.
    """
    width = zmap.shape[1]
    for it in range(item_face.shape[0]):
        f = item_face[it]
        iy = item_row[it]
        i0 = faces[f, 0]
        i1 = faces[f, 1]
        i2 = faces[f, 2]
        a2 = _edge(verts[i0, 0], verts[i0, 1], verts[i1, 0], verts[i1, 1], verts[i2, 0], verts[i2, 1])
        if a2 < 0.0:  # make the projected triangle counter-clockwise
            i1, i2 = i2, i1
            a2 = -a2
        if a2 > 0.0:
            xmin = ti.min(verts[i0, 0], verts[i1, 0], verts[i2, 0])
            xmax = ti.max(verts[i0, 0], verts[i1, 0], verts[i2, 0])
            c0 = ti.max(0, ti.cast(ti.ceil((xmin - x0) * res - 0.5), ti.i32))
            c1 = ti.min(width - 1, ti.cast(ti.floor((xmax - x0) * res - 0.5), ti.i32))
            py = y0 + (ti.cast(iy, ti.f64) + 0.5) / res
            for ix in range(c0, c1 + 1):
                px = x0 + (ti.cast(ix, ti.f64) + 0.5) / res
                e0 = _edge_canon(verts, i1, i2, px, py)  # opposite v0
                e1 = _edge_canon(verts, i2, i0, px, py)  # opposite v1
                e2 = _edge_canon(verts, i0, i1, px, py)  # opposite v2
                ok = _owns(e0, verts[i2, 0] - verts[i1, 0], verts[i2, 1] - verts[i1, 1])
                ok = ok & _owns(e1, verts[i0, 0] - verts[i2, 0], verts[i0, 1] - verts[i2, 1])
                ok = ok & _owns(e2, verts[i1, 0] - verts[i0, 0], verts[i1, 1] - verts[i0, 1])
                if ok == 1:
                    z = (e0 * verts[i0, 2] + e1 * verts[i1, 2] + e2 * verts[i2, 2]) / (e0 + e1 + e2)
                    ti.atomic_max(zmap[iy, ix], ti.cast(z, ti.f32))


@ti.kernel
def occlusion(
    verts: ti.types.ndarray(dtype=ti.f64, ndim=2),
    faces: ti.types.ndarray(dtype=ti.i32, ndim=2),
    item_face: ti.types.ndarray(dtype=ti.i32, ndim=1),
    item_row: ti.types.ndarray(dtype=ti.i32, ndim=1),
    x0: ti.f64,
    y0: ti.f64,
    res: ti.f64,
    tol: ti.f64,
    zmap: ti.types.ndarray(dtype=ti.f32, ndim=2),
    covered: ti.types.ndarray(dtype=ti.i32, ndim=1),
    hidden: ti.types.ndarray(dtype=ti.i32, ndim=1),
):
    """Per face: pixel centres it covers, and those where the Z-map lies more than tol above it.

    Only faces whose normal points up (n_z > 0, from the vertex order) are
    counted: those are the ones that would have to be machined from +Z.
    """
    width = zmap.shape[1]
    for it in range(item_face.shape[0]):
        f = item_face[it]
        iy = item_row[it]
        # upward-facing in the file's own winding?
        j0 = faces[f, 0]
        j1 = faces[f, 1]
        j2 = faces[f, 2]
        nz = _edge(verts[j0, 0], verts[j0, 1], verts[j1, 0], verts[j1, 1], verts[j2, 0], verts[j2, 1])
        i0 = faces[f, 0]
        i1 = faces[f, 1]
        i2 = faces[f, 2]
        a2 = _edge(verts[i0, 0], verts[i0, 1], verts[i1, 0], verts[i1, 1], verts[i2, 0], verts[i2, 1])
        if a2 < 0.0:  # make the projected triangle counter-clockwise
            i1, i2 = i2, i1
            a2 = -a2
        if a2 > 0.0 and nz > 0.0:
            xmin = ti.min(verts[i0, 0], verts[i1, 0], verts[i2, 0])
            xmax = ti.max(verts[i0, 0], verts[i1, 0], verts[i2, 0])
            c0 = ti.max(0, ti.cast(ti.ceil((xmin - x0) * res - 0.5), ti.i32))
            c1 = ti.min(width - 1, ti.cast(ti.floor((xmax - x0) * res - 0.5), ti.i32))
            py = y0 + (ti.cast(iy, ti.f64) + 0.5) / res
            for ix in range(c0, c1 + 1):
                px = x0 + (ti.cast(ix, ti.f64) + 0.5) / res
                e0 = _edge_canon(verts, i1, i2, px, py)
                e1 = _edge_canon(verts, i2, i0, px, py)
                e2 = _edge_canon(verts, i0, i1, px, py)
                ok = _owns(e0, verts[i2, 0] - verts[i1, 0], verts[i2, 1] - verts[i1, 1])
                ok = ok & _owns(e1, verts[i0, 0] - verts[i2, 0], verts[i0, 1] - verts[i2, 1])
                ok = ok & _owns(e2, verts[i1, 0] - verts[i0, 0], verts[i1, 1] - verts[i0, 1])
                if ok == 1:
                    z = (e0 * verts[i0, 2] + e1 * verts[i1, 2] + e2 * verts[i2, 2]) / (e0 + e1 + e2)
                    ti.atomic_add(covered[f], 1)
                    if ti.cast(zmap[iy, ix], ti.f64) > z + tol:
                        ti.atomic_add(hidden[f], 1)


@ti.kernel
def finish(zmap: ti.types.ndarray(dtype=ti.f32, ndim=2), mask: ti.types.ndarray(dtype=ti.u8, ndim=2)):
    """Mask = pixels some triangle covered; NaN elsewhere in the Z-map."""
    for i, j in zmap:
        if zmap[i, j] > -1.0e38:
            mask[i, j] = 1
        else:
            mask[i, j] = 0
            zmap[i, j] = ti.math.nan
