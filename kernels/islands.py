"""8-connected islands of equal value in a label image, by union-find over row runs.

A run is a maximal stretch of one row with one value >= 0. ``count_runs``
counts the runs of each row in parallel; the host turns the counts into
offsets. ``label_runs`` then, in one launch:

1. writes the runs of each row in parallel (columns [start, end), value);
2. walks each pair of adjacent rows with two pointers and unites every two
   runs of equal value that touch, diagonals included (a run [s, e) touches
   a run [s', e') of the row above when s' <= e and e' >= s). The union
   keeps the lower run index as the root, so a root is always its island's
   first run in raster order;
3. numbers the islands value after value, each value's islands in the
   order of their roots (a counting sort over the values), which is the
   numbering of one ``scipy.ndimage.label`` call per value;
4. paints each run's island into the label image, rows in parallel.

Steps 2 and 3 are serial (a few runs per row); a fresh process pays one
kernel load for them, not one per step. numpy twin:
``tpath._reference.islands_reference``. Checked on x64 (CPU).
"""

import taichi as ti


@ti.kernel
def count_runs(
    values: ti.types.ndarray(dtype=ti.i32, ndim=2),
    counts: ti.types.ndarray(dtype=ti.i32, ndim=1),
    row_max: ti.types.ndarray(dtype=ti.i32, ndim=1),
):
    """counts[i] = number of runs of row i; row_max[i] = its largest value (-1 when none)."""
    for i in range(values.shape[0]):  # rows in parallel
        n = 0
        prev = -1
        top = -1
        for j in range(values.shape[1]):
            v = values[i, j]
            if v >= 0 and v != prev:
                n += 1
            top = ti.max(top, v)
            prev = v
        counts[i] = n
        row_max[i] = top


@ti.func
def _find(parent: ti.template(), x: ti.i32) -> ti.i32:
    """Root of x, halving the path on the way."""
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@ti.kernel
def label_runs(
    values: ti.types.ndarray(dtype=ti.i32, ndim=2),
    offsets: ti.types.ndarray(dtype=ti.i32, ndim=1),
    start: ti.types.ndarray(dtype=ti.i32, ndim=1),
    end: ti.types.ndarray(dtype=ti.i32, ndim=1),
    value: ti.types.ndarray(dtype=ti.i32, ndim=1),
    parent: ti.types.ndarray(dtype=ti.i32, ndim=1),
    per_value: ti.types.ndarray(dtype=ti.i32, ndim=1),
    run_label: ti.types.ndarray(dtype=ti.i32, ndim=1),
    island_value: ti.types.ndarray(dtype=ti.i32, ndim=1),
    labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
) -> ti.i32:
    """Label every island; returns their number.

    offsets : (H + 1,) from ``count_runs``; start, end, value, parent,
    run_label : (R,) scratch, R = offsets[H] >= 1; per_value : (V,) int32
    zeros, V > the largest value; island_value : (R,) out, the value of
    island k at k; labels : (H, W) out, island id or -1.
    """
    h = values.shape[0]
    w = values.shape[1]
    n_runs = offsets[h]
    for i in range(h):  # 1. the runs of each row, rows in parallel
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
    for r in range(n_runs):
        parent[r] = r
    ti.loop_config(serialize=True)
    for i in range(1, h):  # 2. unite touching runs of adjacent rows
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
    for r in range(n_runs):  # parent[r] <= r: in order, parent[parent[r]] is a root; count islands per value
        parent[r] = parent[parent[r]]
        if parent[r] == r:
            per_value[value[r]] += 1
    n = 0
    ti.loop_config(serialize=True)
    for v in range(per_value.shape[0]):  # 3. first island id of each value
        c = per_value[v]
        per_value[v] = n
        n += c
    ti.loop_config(serialize=True)
    for r in range(n_runs):  # roots in raster order: ids in order within each value
        if parent[r] == r:
            k = per_value[value[r]]
            per_value[value[r]] = k + 1
            run_label[r] = k
            island_value[k] = value[r]
        else:
            run_label[r] = run_label[parent[r]]
    for i in range(h):  # 4. paint, rows in parallel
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
    return n
