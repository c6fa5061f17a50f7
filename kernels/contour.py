"""Marching squares on a labelled field: every level of every label in one pass.

Algorithm (host wrapper: ``tpath.contours.extract_levels``):

1. ``count_segments``, parallel over cell rows (serial along a row): a cell
   (r, c) is the square of pixel centres (r, c), (r, c+1), (r+1, c+1),
   (r+1, c). It is used only if its four corners carry the same label
   lab >= 0. Its levels are L_i = offset[lab] + i * step[lab], i = 0, 1, ...
   (i < n_max); level i crosses the cell if min <= L_i < max of the corners
   (a corner is "above" when value > L_i, as in skimage). A cell may cross
   several levels. Each crossing gives one segment, two in a saddle cell.
   A cheap test (two level evaluations) lists each row's crossing cells;
   the exact count (all levels, saddles) runs over those only.
2. The host turns the row counts into row offsets (numpy cumsum).
3. ``emit_segments`` recomputes the candidate cells and writes the segments of
   row r from ``row_offset[r]`` on, in (column, level, first side) order, so
   the output does not depend on thread order.
4. ``link_segments``, parallel over segments: the successor of a segment is
   the segment of the neighbouring cell, same level, that starts on the
   shared edge (a crossing point is identified by its edge and level index,
   so neighbouring cells share end points exactly). Segments are sorted by
   cell: a right/left neighbour's segments are adjacent, one above/below is
   found by binary search within its row.
5. ``chain_segments``, one serialized loop: walks the open chains from their
   heads, then the cycles from their lowest segment, writing the points.

Corners and sides of a cell, counter-clockwise in the XY plane (x = column,
y = row, row 0 lowest Y): corner 0 (r, c), 1 (r, c+1), 2 (r+1, c+1),
3 (r+1, c); side k joins corner k to corner k+1: 0 = row r, 1 = column c+1,
2 = row r+1, 3 = column c. A segment runs from the side where the
counter-clockwise walk around the cell leaves the "above" corners to the
side where it enters them, so the higher field is on the left of every
curve (counter-clockwise around maxima in XY). Saddle cells (corners 0 and 2
above, or 1 and 3) join the above corners when ``saddle`` is 0 and the
corner mean is above the level or ``saddle`` is 2 ("high"); otherwise
(``saddle`` 1, "low", skimage's default) the below corners are joined.

Crossing points are linear interpolations along the edge, computed in
float64 from the float32 field exactly like skimage.measure.find_contours:
t = (L - a) / (b - a), a the corner with the lower row/column index.

Checked on: x64 CPU. Precision: float64 arithmetic on float32 inputs; points
agree with skimage to 1e-9 px.
"""

import functools

import taichi as ti

from . import lanes as ln


@ti.func
def _floor_clamped(x: ti.f64) -> ti.i32:
    """floor(x) + 2 for x in [-2, 2**31 - 4], clamped outside (no libm call)."""
    return ti.cast(ti.min(ti.max(x, -2.0), 2147483644.0) + 2.0, ti.i32)


@ti.func
def _level_start(lo: ti.f64, off: ti.f64, inv: ti.f64, n_max: ti.i32) -> ti.i32:
    """An index i <= the first level index with L_i >= lo (never negative, at most n_max)."""
    return ti.min(ti.max(_floor_clamped((lo - off) * inv) - 3, 0), n_max)


@ti.func
def _maybe_crossing(lo: ti.f64, hi: ti.f64, off: ti.f64, st: ti.f64, inv: ti.f64,
                    n_max: ti.i32) -> ti.i32:
    """1 when a level off + i*step, 0 <= i < n_max, lies in [lo, hi) (0 otherwise).

    The first level index >= lo is floor((lo - off) / step) or the next one
    (float64 rounding of the quotient is far below 1 for any index < 2**31),
    so two exact level evaluations decide.
    """
    i = ti.max(_floor_clamped((lo - off) * inv) - 2, 0)
    lev0 = off + ti.cast(i, ti.f64) * st
    lev1 = off + ti.cast(i + 1, ti.f64) * st
    first = ti.select(lev0 < lo, i + 1, i)
    lev = ti.select(lev0 < lo, lev1, lev0)
    return ti.select((first < n_max) & (lev < hi), 1, 0)


@ti.func
def _not_finite(v: ti.f32) -> ti.i32:
    """1 for NaN or inf (bit test, immune to fast-math)."""
    return ti.select((ti.bit_cast(v, ti.i32) & 0x7F800000) == 0x7F800000, 1, 0)


@ti.func
def _bad_label(lab: ti.i32, n_lab: ti.i32) -> ti.i32:
    return ti.select((lab < -1) | (lab >= n_lab), 1, 0)


@ti.func
def _above_mask(v0: ti.f64, v1: ti.f64, v2: ti.f64, v3: ti.f64, lev: ti.f64) -> ti.i32:
    m = 0
    if v0 > lev:
        m |= 1
    if v1 > lev:
        m |= 2
    if v2 > lev:
        m |= 4
    if v3 > lev:
        m |= 8
    return m


@ti.func
def _side_point(side: ti.i32, r: ti.i32, c: ti.i32, v0: ti.f64, v1: ti.f64, v2: ti.f64,
                v3: ti.f64, lev: ti.f64) -> ti.types.vector(2, ti.f64):
    pr = ti.cast(r, ti.f64)
    pc = ti.cast(c, ti.f64)
    if side == 0:
        pc += (lev - v0) / (v1 - v0)
    elif side == 1:
        pr += (lev - v1) / (v2 - v1)
        pc += 1.0
    elif side == 2:
        pr += 1.0
        pc += (lev - v3) / (v2 - v3)
    else:
        pr += (lev - v0) / (v3 - v0)
    return ti.Vector([pr, pc], ti.f64)


@ti.func
def _leaving_side(m: ti.i32) -> ti.i32:
    """The side where the ccw walk goes from an above to a below corner (non-saddle)."""
    k = 0
    for j in ti.static(range(4)):
        if ((m >> j) & 1) == 1 and ((m >> ((j + 1) % 4)) & 1) == 0:
            k = j
    return k


@ti.func
def _entering_side(m: ti.i32) -> ti.i32:
    k = 0
    for j in ti.static(range(4)):
        if ((m >> j) & 1) == 0 and ((m >> ((j + 1) % 4)) & 1) == 1:
            k = j
    return k


@ti.func
def _join_above(m: ti.i32, v0: ti.f64, v1: ti.f64, v2: ti.f64, v3: ti.f64, lev: ti.f64,
                saddle: ti.i32) -> ti.i32:
    res = 0
    if saddle == 2:
        res = 1
    elif saddle == 0:
        if (v0 + v1 + v2 + v3) * 0.25 > lev:
            res = 1
    return res


@ti.func
def _corners(field: ti.template(), r: ti.i32, c: ti.i32):
    """Cell (r, c)'s corners in float64, counter-clockwise from (r, c): a, b, e, d, and their min and max."""
    a = ti.cast(field[r, c], ti.f64)
    b = ti.cast(field[r, c + 1], ti.f64)
    e = ti.cast(field[r + 1, c + 1], ti.f64)
    d = ti.cast(field[r + 1, c], ti.f64)
    return a, b, e, d, ti.min(ti.min(a, b), ti.min(d, e)), ti.max(ti.max(a, b), ti.max(d, e))


@ti.func
def _exact_count(field: ti.template(), labels: ti.template(), offset: ti.template(), step: ti.template(),
                 inv_step: ti.template(), n_max: ti.i32, cand: ti.template(), r: ti.i32, n_c: ti.i32) -> ti.i32:
    """Segments of cell row r: every level of each of its n_c candidate cells, two in a saddle cell."""
    cnt = 0
    for j in range(n_c):
        c = cand[r, j]
        lab = labels[r, c]
        a, b, e, d, lo, hi = _corners(field, r, c)
        o = offset[lab]
        st = step[lab]
        i = _level_start(lo, o, inv_step[lab], n_max)
        while i < n_max:
            lev = o + ti.cast(i, ti.f64) * st
            if lev >= hi:
                break
            if lev >= lo:
                m = _above_mask(a, b, e, d, lev)
                cnt += 1
                if m == 5 or m == 10:
                    cnt += 1
            i += 1
    return cnt


@ti.kernel
def count_segments(field: ti.types.ndarray(dtype=ti.f32, ndim=2),
                   labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
                   offset: ti.types.ndarray(dtype=ti.f64, ndim=1),
                   step: ti.types.ndarray(dtype=ti.f64, ndim=1),
                   inv_step: ti.types.ndarray(dtype=ti.f64, ndim=1),
                   n_max: ti.i32,
                   cand: ti.types.ndarray(dtype=ti.i32, ndim=2),
                   row_cand: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   row_count: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   row_bad: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   row_bad_label: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    """First pass, parallel over cell rows r (H-1 of them).

    cand[r, :row_cand[r]] receives the columns of row r's cells that cross
    at least one level; row_count[r] the segments of row r; row_bad[r] the
    non-finite corners of its used cells; row_bad_label[r] the pixels of rows
    r, r+1 whose label is < -1 or >= len(offset) (never used).
    cand: (H-1, W-1) int32.
    """
    h = field.shape[0]
    w = field.shape[1]
    n_lab = offset.shape[0]
    for r in range(h - 1):
        n_c = 0
        bad = 0
        la = labels[r, 0]
        ld = labels[r + 1, 0]
        bad_lab = _bad_label(la, n_lab) + _bad_label(ld, n_lab)
        fa = field[r, 0]
        fd = field[r + 1, 0]
        nfa = _not_finite(fa)
        nfd = _not_finite(fd)
        cur = -1
        off = ti.cast(0.0, ti.f64)
        st = ti.cast(1.0, ti.f64)
        inv = ti.cast(1.0, ti.f64)
        for c in range(w - 1):
            lb = labels[r, c + 1]
            lc = labels[r + 1, c + 1]
            fb = field[r, c + 1]
            fe = field[r + 1, c + 1]
            nfb = _not_finite(fb)
            nfe = _not_finite(fe)
            bad_lab += _bad_label(lb, n_lab) + _bad_label(lc, n_lab)
            if la >= 0 and la < n_lab and lb == la and lc == la and ld == la:
                nf = nfa + nfb + nfd + nfe
                if nf != 0:
                    bad += nf
                else:
                    if la != cur:  # per-label levels, reloaded only when the label changes
                        cur = la
                        off = offset[la]
                        st = step[la]
                        inv = inv_step[la]
                    lo = ti.cast(ti.min(ti.min(fa, fb), ti.min(fd, fe)), ti.f64)
                    hi = ti.cast(ti.max(ti.max(fa, fb), ti.max(fd, fe)), ti.f64)
                    if _maybe_crossing(lo, hi, off, st, inv, n_max) == 1:
                        cand[r, n_c] = c
                        n_c += 1
            la = lb
            ld = lc
            fa = fb
            fd = fe
            nfa = nfb
            nfd = nfe
        row_cand[r] = n_c
        row_bad[r] = bad
        row_bad_label[r] = bad_lab
        row_count[r] = _exact_count(field, labels, offset, step, inv_step, n_max, cand, r, n_c)


@ti.kernel
def emit_segments(field: ti.types.ndarray(dtype=ti.f32, ndim=2),
                  labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
                  offset: ti.types.ndarray(dtype=ti.f64, ndim=1),
                  step: ti.types.ndarray(dtype=ti.f64, ndim=1),
                  inv_step: ti.types.ndarray(dtype=ti.f64, ndim=1),
                  n_max: ti.i32,
                  saddle: ti.i32,
                  cand: ti.types.ndarray(dtype=ti.i32, ndim=2),
                  row_cand: ti.types.ndarray(dtype=ti.i32, ndim=1),
                  row_offset: ti.types.ndarray(dtype=ti.i32, ndim=1),
                  row_written: ti.types.ndarray(dtype=ti.i32, ndim=1),
                  seg_cell: ti.types.ndarray(dtype=ti.i32, ndim=1),
                  seg_level: ti.types.ndarray(dtype=ti.i32, ndim=1),
                  seg_side: ti.types.ndarray(dtype=ti.i32, ndim=1),
                  seg_pts: ti.types.ndarray(dtype=ti.f64, ndim=2)):
    """Second pass over the candidate cells of ``count_segments``, parallel over rows.

    Segment k: seg_cell = r * (W-1) + c, seg_level = i, seg_side = from_side |
    to_side << 2, seg_pts[k] = start (row, col), end (row, col). Row r writes
    from row_offset[r] (row_offset: (H,) int32, row_offset[H-1] = total) and
    reports its count in row_written[r] (the host checks it against pass 1).
    """
    h = field.shape[0]
    w = field.shape[1]
    for r in range(h - 1):
        k = row_offset[r]
        k_end = row_offset[r + 1]
        for j in range(row_cand[r]):
            c = cand[r, j]
            lab = labels[r, c]
            a, b, e, d, lo, hi = _corners(field, r, c)  # ccw: 0 (r,c)=a, 1 (r,c+1)=b, 2 (r+1,c+1)=e, 3 (r+1,c)=d
            o = offset[lab]
            st = step[lab]
            cell = r * (w - 1) + c
            i = _level_start(lo, o, inv_step[lab], n_max)
            while i < n_max:
                lev = o + ti.cast(i, ti.f64) * st
                if lev >= hi:
                    break
                if lev >= lo:
                    m = _above_mask(a, b, e, d, lev)
                    n_seg = 1
                    s_from0 = 0
                    s_to0 = 0
                    s_from1 = 0
                    s_to1 = 0
                    if m == 5 or m == 10:
                        n_seg = 2
                        s_from0 = ti.select(m == 5, 0, 1)
                        s_from1 = s_from0 + 2
                        delta = 3
                        if _join_above(m, a, b, e, d, lev, saddle) == 1:
                            delta = 1
                        s_to0 = (s_from0 + delta) % 4
                        s_to1 = (s_from1 + delta) % 4
                    else:
                        s_from0 = _leaving_side(m)
                        s_to0 = _entering_side(m)
                    for q in range(n_seg):
                        sf = s_from0
                        stt = s_to0
                        if q == 1:
                            sf = s_from1
                            stt = s_to1
                        if k < k_end:
                            p0 = _side_point(sf, r, c, a, b, e, d, lev)
                            p1 = _side_point(stt, r, c, a, b, e, d, lev)
                            seg_cell[k] = cell
                            seg_level[k] = i
                            seg_side[k] = sf | (stt << 2)
                            seg_pts[k, 0] = p0[0]
                            seg_pts[k, 1] = p0[1]
                            seg_pts[k, 2] = p1[0]
                            seg_pts[k, 3] = p1[1]
                        k += 1
                i += 1
        row_written[r] = k - row_offset[r]


@ti.kernel
def link_and_chain(seg_cell: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   seg_level: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   seg_side: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   row_offset: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   n_cols: ti.i32,
                   nxt: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   has_prev: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   seg_pts: ti.types.ndarray(dtype=ti.f64, ndim=2),
                   visited: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   out_pts: ti.types.ndarray(dtype=ti.f64, ndim=2),
                   ch_seg: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   ch_start: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   ch_count: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   ch_closed: ti.types.ndarray(dtype=ti.i32, ndim=1),
                   n_out: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    """Link the segments, then chain them into polylines: one kernel, so a process loads one module.

    Link (segments in parallel): nxt[s] = the segment that continues s (-1
    if none); has_prev[t] = 1 for every successor. n_cols = W - 1 cells per
    row; has_prev must be zero on entry. Each crossing point ends at most one
    segment and starts at most one, so no write races.

    Chain (one thread, deterministic): open chains first, in the order of
    their head segment, then cycles in the order of their lowest segment.
    out_pts: (>= n + n_open, 2) float64 (2 n always suffices); a chain gets
    the start point of each segment, plus the end point of its last segment
    when open. visited must be zero on entry. n_out[0] = chains written,
    n_out[1] = points written, n_out[2] = zero-length segments.
    """
    n_rows = row_offset.shape[0] - 1
    for s in range(seg_cell.shape[0]):
        cell = seg_cell[s]
        r = cell // n_cols
        c = cell - r * n_cols
        to = seg_side[s] >> 2
        nr = r
        nc = c
        if to == 0:
            nr = r - 1
        elif to == 1:
            nc = c + 1
        elif to == 2:
            nr = r + 1
        else:
            nc = c - 1
        want = ((to + 2) % 4)
        lev = seg_level[s]
        res = -1
        if nr >= 0 and nr < n_rows and nc >= 0 and nc < n_cols:
            target = nr * n_cols + nc
            j = s + 1  # right neighbour: its segments follow this cell's
            end = row_offset[nr + 1]
            if to == 3:  # left neighbour: its segments precede this cell's
                j = s - 1
                while j >= row_offset[nr] and seg_cell[j] >= target:
                    j -= 1
                j += 1
            elif to != 1:  # row above or below: binary search in that row
                lo = row_offset[nr]
                hi = end
                while lo < hi:
                    mid = (lo + hi) // 2
                    if seg_cell[mid] < target:
                        lo = mid + 1
                    else:
                        hi = mid
                j = lo
            else:
                while j < end and seg_cell[j] < target:
                    j += 1
            while j < end:
                if seg_cell[j] != target:
                    break
                if seg_level[j] == lev and (seg_side[j] & 3) == want:
                    res = j
                j += 1
        nxt[s] = res
        if res >= 0:
            has_prev[res] = 1
    n = nxt.shape[0]
    ti.loop_config(serialize=True)
    for _ in range(1):
        n_ch = 0
        cur = 0
        n_dup = 0
        for phase in range(2):
            for s in range(n):
                take = 0
                if phase == 0:
                    if has_prev[s] == 0:
                        take = 1
                elif visited[s] == 0:
                    take = 1
                if take == 1:
                    ch_seg[n_ch] = s
                    ch_start[n_ch] = cur
                    t = s
                    last = s
                    while t >= 0:
                        if visited[t] == 1:
                            break
                        visited[t] = 1
                        out_pts[cur, 0] = seg_pts[t, 0]
                        out_pts[cur, 1] = seg_pts[t, 1]
                        if seg_pts[t, 0] == seg_pts[t, 2] and seg_pts[t, 1] == seg_pts[t, 3]:
                            n_dup += 1  # zero-length segment: a corner exactly at the level
                        cur += 1
                        last = t
                        t = nxt[t]
                    if phase == 0:
                        out_pts[cur, 0] = seg_pts[last, 2]
                        out_pts[cur, 1] = seg_pts[last, 3]
                        cur += 1
                    ch_count[n_ch] = cur - ch_start[n_ch]
                    ch_closed[n_ch] = phase
                    n_ch += 1
        n_out[0] = n_ch
        n_out[1] = cur
        n_out[2] = n_dup


# --------------------------------------------------------------------------- the candidate scan in SIMD lanes (CPU)

#: cells per step of :func:`count_segments_lanes`
LANES = 16


@functools.cache
def count_segments_lanes():
    """:func:`count_segments` with its candidate scan 16 cells at a time in SIMD vectors (CPU).

    Arguments as :func:`count_segments`, with the field and the labels also
    viewed as (H, W / 4) 4-vectors in front (``field4``, ``labels4``; W a
    multiple of 4). A cell's four corners come from the row's blocks of 16
    pixels and the next block's first; the cheap crossing test runs on all
    16 cells at once, in the same float64 arithmetic, and the candidates are
    listed in column order, as by the scalar scan, so the counts and the
    candidate lists are the same. The exact count over the candidates is
    the scalar one (:func:`_exact_count`). Compile and call it inside
    ``tpath.runtime.kernel_settings(lanes=True)``; then run
    :func:`emit_segments` inside ``kernel_settings()`` too, so that both
    passes round the levels alike.
    """

    @ti.kernel
    def kernel(field4: ti.types.ndarray(dtype=ln.F4, ndim=2),
               labels4: ti.types.ndarray(dtype=ln.I4, ndim=2),
               field: ti.types.ndarray(dtype=ti.f32, ndim=2),
               labels: ti.types.ndarray(dtype=ti.i32, ndim=2),
               offset: ti.types.ndarray(dtype=ti.f64, ndim=1),
               step: ti.types.ndarray(dtype=ti.f64, ndim=1),
               inv_step: ti.types.ndarray(dtype=ti.f64, ndim=1),
               n_max: ti.i32,
               cand: ti.types.ndarray(dtype=ti.i32, ndim=2),
               row_cand: ti.types.ndarray(dtype=ti.i32, ndim=1),
               row_count: ti.types.ndarray(dtype=ti.i32, ndim=1),
               row_bad: ti.types.ndarray(dtype=ti.i32, ndim=1),
               row_bad_label: ti.types.ndarray(dtype=ti.i32, ndim=1)):
        h = field.shape[0]
        w = field.shape[1]
        n_lab = offset.shape[0]
        n_blocks = (w + LANES - 1) // LANES  # every pixel column (its label is checked), cells to W - 2
        for r in range(h - 1):
            lane = ti.Vector([k for k in ti.static(range(LANES))])
            n_c = 0
            bad = 0
            bad_lab = 0
            fa = ln.load(field4, r, 0, 4)  # corners (r, c) = a, (r + 1, c) = d; b, e one column right
            fd = ln.load(field4, r + 1, 0, 4)
            la = ln.load(labels4, r, 0, 4)
            ld = ln.load(labels4, r + 1, 0, 4)
            for jb in range(n_blocks):
                c0 = jb * LANES
                g_next = 4 * (jb + 1)
                na = ln.load(field4, r, g_next, 4)
                nd = ln.load(field4, r + 1, g_next, 4)
                nla = ln.load(labels4, r, g_next, 4)
                nld = ln.load(labels4, r + 1, g_next, 4)
                fb = ln.right(fa, na, LANES)
                fe = ln.right(fd, nd, LANES)
                lb = ln.right(la, nla, LANES)
                lc = ln.right(ld, nld, LANES)
                # comparisons as int32 0/1 lanes before they are combined or read lane by lane (Taichi 1.7's
                # vector comparisons only feed a select as they come)
                col = lane + c0
                pix = ln.i32(col < w)
                bl = ln.i32(la < -1) | ln.i32(la >= n_lab)
                bl += ln.i32(ld < -1) | ln.i32(ld >= n_lab)
                bad_lab += (pix * bl).sum()
                cell = (ln.i32(col < w - 1) & ln.i32(la >= 0) & ln.i32(la < n_lab) & ln.i32(lb == la)
                        & ln.i32(lc == la) & ln.i32(ld == la))
                # finite: v - v == 0, false for NaN and inf (ordered comparisons, no fast math here)
                nf = 4 - (ln.i32(fa - fa == 0.0) + ln.i32(fb - fb == 0.0) + ln.i32(fd - fd == 0.0)
                          + ln.i32(fe - fe == 0.0))
                bad += (cell * nf).sum()
                use = cell & ln.i32(nf == 0)
                if use.sum() != 0:
                    lo = ln.f64(ti.min(ti.min(fa, fb), ti.min(fd, fe)), LANES)
                    hi = ln.f64(ti.max(ti.max(fa, fb), ti.max(fd, fe)), LANES)
                    lab = la * use  # a valid label in every lane
                    off = ti.Vector([offset[lab[k]] for k in ti.static(range(LANES))])
                    st = ti.Vector([step[lab[k]] for k in ti.static(range(LANES))])
                    inv = ti.Vector([inv_step[lab[k]] for k in ti.static(range(LANES))])
                    # _maybe_crossing, lane by lane where Taichi cannot convert a whole vector
                    xc = ti.min(ti.max((lo - off) * inv, -2.0), 2147483644.0) + 2.0
                    i0 = ti.max(ti.Vector([ti.cast(xc[k], ti.i32) for k in ti.static(range(LANES))]) - 2, 0)
                    fi = ti.Vector([ti.cast(i0[k], ti.f64) for k in ti.static(range(LANES))])
                    lev0 = off + fi * st
                    lev1 = off + (fi + 1.0) * st  # the float64 of i0 + 1, exactly
                    below = ln.i32(lev0 < lo)
                    lev = ti.select(below != 0, lev1, lev0)
                    hit = use & ln.i32(i0 + below < n_max) & ln.i32(lev < hi)
                    for k in ti.static(range(LANES)):
                        if hit[k] != 0:
                            cand[r, n_c] = c0 + k
                            n_c += 1
                fa, fd, la, ld = na, nd, nla, nld
            row_cand[r] = n_c
            row_bad[r] = bad
            row_bad_label[r] = bad_lab
            row_count[r] = _exact_count(field, labels, offset, step, inv_step, n_max, cand, r, n_c)

    return kernel
