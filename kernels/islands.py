"""8-connected islands of equal value in a label image, by union-find over row runs.

A run is a maximal stretch of one row with one value >= 0. Runs are
counted and written per row in parallel (``count_runs``, ``emit_runs``);
``join_runs`` then walks each pair of adjacent rows with two pointers and
unites every pair of runs of equal value that touch, diagonals included
(a run [s, e) touches a run [s', e') of the row above when s' <= e and
e' >= s). The union keeps the lower run index as the root, so a root is
always the island's first run in raster order, and after the final
flattening every run points at its root. ``paint_runs`` writes one label
per run back into the image.

The union-find is serial (one pass over the runs, a few per row); the
image passes are parallel over rows. numpy twin: one
``scipy.ndimage.label`` per value (``tpath._reference.islands_reference``).
Checked on x64 (CPU).
"""

import taichi as ti


@ti.kernel
def count_runs(values: ti.types.ndarray(dtype=ti.i32, ndim=2), counts: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    """counts[i] = number of runs of row i."""
    for i in range(values.shape[0]):  # rows in parallel
        n = 0
        prev = -1
        for j in range(values.shape[1]):
            v = values[i, j]
            if v >= 0 and v != prev:
                n += 1
            prev = v
        counts[i] = n


@ti.kernel
def emit_runs(
    values: ti.types.ndarray(dtype=ti.i32, ndim=2),
    offsets: ti.types.ndarray(dtype=ti.i32, ndim=1),
    start: ti.types.ndarray(dtype=ti.i32, ndim=1),
    end: ti.types.ndarray(dtype=ti.i32, ndim=1),
    value: ti.types.ndarray(dtype=ti.i32, ndim=1),
):
    """Runs of row i at offsets[i] .. offsets[i + 1] - 1: columns [start, end) and their value."""
    w = values.shape[1]
    for i in range(values.shape[0]):  # rows in parallel
        r = offsets[i]
        prev = -1
        for j in range(w):
            v = values[i, j]
            if v != prev:
                if prev >= 0:
                    end[r - 1] = j
                if v >= 0:
                    start[r] = j
                    value[r] = v
                    r += 1
            prev = v
        if prev >= 0:
            end[r - 1] = w


@ti.func
def _find(parent: ti.template(), x: ti.i32) -> ti.i32:
    """Root of x, halving the path on the way."""
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@ti.kernel
def join_runs(
    offsets: ti.types.ndarray(dtype=ti.i32, ndim=1),
    start: ti.types.ndarray(dtype=ti.i32, ndim=1),
    end: ti.types.ndarray(dtype=ti.i32, ndim=1),
    value: ti.types.ndarray(dtype=ti.i32, ndim=1),
    parent: ti.types.ndarray(dtype=ti.i32, ndim=1),
):
    """parent[r] = the first run (lowest index) of r's 8-connected island of equal value."""
    n_rows = offsets.shape[0] - 1
    for r in range(parent.shape[0]):
        parent[r] = r
    ti.loop_config(serialize=True)
    for i in range(1, n_rows):
        p = offsets[i - 1]
        p_end = offsets[i]
        for r in range(offsets[i], offsets[i + 1]):
            s = start[r]
            e = end[r]
            while p < p_end and end[p] < s:  # ends left of s - 1: touches no later run either
                p += 1
            q = p
            while q < p_end and start[q] <= e:
                if value[q] == value[r]:
                    a = _find(parent, q)
                    b = _find(parent, r)
                    if a < b:
                        parent[b] = a
                    elif b < a:
                        parent[a] = b
                q += 1
    ti.loop_config(serialize=True)
    for r in range(parent.shape[0]):  # parent[r] <= r: in order, parent[parent[r]] is a root
        parent[r] = parent[parent[r]]


@ti.kernel
def paint_runs(
    offsets: ti.types.ndarray(dtype=ti.i32, ndim=1),
    start: ti.types.ndarray(dtype=ti.i32, ndim=1),
    end: ti.types.ndarray(dtype=ti.i32, ndim=1),
    run_label: ti.types.ndarray(dtype=ti.i32, ndim=1),
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
):
    """labels[i, j] = run_label of the run holding (i, j), -1 between runs."""
    w = labels.shape[1]
    for i in range(labels.shape[0]):  # rows in parallel
        j = 0
        for r in range(offsets[i], offsets[i + 1]):
            while j < start[r]:
                labels[i, j] = -1
                j += 1
            lab = run_label[r]
            while j < end[r]:
                labels[i, j] = lab
                j += 1
        while j < w:
            labels[i, j] = -1
            j += 1
