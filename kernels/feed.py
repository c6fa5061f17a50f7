"""Machining-time kernels (SPEC 7): the "blended" feed model's knot speeds and whole model,
and the "linuxcnc" model's planner pass (``parabolic_blend_times``, at the end).

A path of N points is parametrised by a length s; segment i (into point i,
i >= 1) has length ``seg_len[i]`` and tangential acceleration limit
``seg_acc[i]``; ``knot_limit[k]`` caps the speed at point k (0 at the ends,
at move-kind changes and at sharp corners). The knot speeds are the
largest ones reachable with constant acceleration on every segment:

    forward:  u[k+1] = min(knot_limit[k+1], sqrt(u[k]^2 + 2 a[k+1] s[k+1]))
    backward: u[k]   = min(u[k],            sqrt(u[k+1]^2 + 2 a[k+1] s[k+1]))

Both passes are inherently serial; each runs as one serialised loop
(``ti.loop_config(serialize=True)``) inside a single kernel launch, so the
result does not depend on threads. float64 in, float64 out; identical to
the Python-loop twin ``tpath._reference.knot_speeds_reference`` up to the
last bits of sqrt. Checked on x64 (CPU).
"""

import taichi as ti


@ti.func
def _passes(seg_len: ti.template(), seg_acc: ti.template(), speed: ti.template()):
    """The forward then the backward pass over ``speed`` (N,), which holds the knot limits on entry."""
    n = speed.shape[0]
    ti.loop_config(serialize=True)
    for k in range(n - 1):
        reach = ti.sqrt(speed[k] * speed[k] + 2.0 * seg_acc[k + 1] * seg_len[k + 1])
        speed[k + 1] = ti.min(speed[k + 1], reach)
    ti.loop_config(serialize=True)
    for j in range(n - 1):
        k = n - 2 - j
        reach = ti.sqrt(speed[k + 1] * speed[k + 1] + 2.0 * seg_acc[k + 1] * seg_len[k + 1])
        speed[k] = ti.min(speed[k], reach)


@ti.kernel
def knot_speeds(
    seg_len: ti.types.ndarray(dtype=ti.f64, ndim=1),
    seg_acc: ti.types.ndarray(dtype=ti.f64, ndim=1),
    knot_limit: ti.types.ndarray(dtype=ti.f64, ndim=1),
    speed: ti.types.ndarray(dtype=ti.f64, ndim=1),
):
    """Knot speeds ``speed`` (N,) from ``seg_len`` (N,) mm, ``seg_acc`` (N,) mm/s^2, ``knot_limit`` (N,) mm/s."""
    n = speed.shape[0]
    for k in range(n):
        speed[k] = knot_limit[k]
    _passes(seg_len, seg_acc, speed)


@ti.kernel
def time_model(
    mach: ti.types.ndarray(dtype=ti.f64, ndim=2),
    tip: ti.types.ndarray(dtype=ti.f64, ndim=2),
    move: ti.types.ndarray(dtype=ti.i32, ndim=1),
    limits: ti.types.ndarray(dtype=ti.f64, ndim=1),
    seg_len: ti.types.ndarray(dtype=ti.f64, ndim=1),
    vlim: ti.types.ndarray(dtype=ti.f64, ndim=1),
    seg_acc: ti.types.ndarray(dtype=ti.f64, ndim=1),
    tip_len: ti.types.ndarray(dtype=ti.f64, ndim=1),
    knot_limit: ti.types.ndarray(dtype=ti.f64, ndim=1),
    speed: ti.types.ndarray(dtype=ti.f64, ndim=1),
    seg_t: ti.types.ndarray(dtype=ti.f64, ndim=1),
    unit: ti.types.ndarray(dtype=ti.f64, ndim=2),
    prev: ti.types.ndarray(dtype=ti.i32, ndim=1),
    nxt: ti.types.ndarray(dtype=ti.i32, ndim=1),
):
    """The whole feed model of ``tpath.kinematics.estimate_time`` in one launch, N >= 3 points.

    mach : (N, 5) X Y Z mm, B C deg; tip : (N, 3) mm; move : (N,) codes
    (2 = RAPID). limits : (16,) float64: feed and rapid (mm/s), the five axis
    velocities (mm/s, deg/s), the five axis accelerations (mm/s^2, deg/s^2),
    rho (mm/rad), cos(corner_stop) - 1e-12, the zero tip length (mm) and the
    "no limit" value. Writes what ``segment_limits`` (seg_len, vlim, seg_acc,
    tip_len), ``knot_limits`` (knot_limit), ``knot_speeds`` (speed) and
    ``segment_times`` (seg_t) return, all (N,) float64; unit (N, 3) f64 and
    prev, nxt (N,) int32 are scratch. Same formulas as those numpy
    functions, to the last few bits (LLVM may fuse a multiply and an add).
    Every loop is serialised: at a few microseconds of work per thousand
    points, waking the thread pool for a parallel loop (about 0.1 ms on the
    CPU) would cost more than it shares.
    """
    n = speed.shape[0]
    zero_mm = limits[14]
    big = limits[15]
    deg = ti.f64(3.141592653589793 / 180.0)  # typed: a bare literal would be float32
    seg_len[0] = 0.0
    vlim[0] = ti.f64(ti.math.inf)
    seg_acc[0] = 0.0
    tip_len[0] = 0.0
    ti.loop_config(serialize=True)
    for i in range(1, n):  # segment i, from point i - 1 to point i
        dx = tip[i, 0] - tip[i - 1, 0]
        dy = tip[i, 1] - tip[i - 1, 1]
        dz = tip[i, 2] - tip[i - 1, 2]
        length = ti.sqrt(dx * dx + dy * dy + dz * dz)
        rb = ti.abs(mach[i, 3] - mach[i - 1, 3]) * deg * limits[12]
        rc = ti.abs(mach[i, 4] - mach[i - 1, 4]) * deg * limits[12]
        seg = ti.sqrt(length * length + rb * rb + rc * rc)
        v = ti.f64(ti.math.inf)
        if length > zero_mm:
            nominal = limits[0]
            if move[i] == 2:
                nominal = limits[1]
            v = nominal * seg / length
        a = big
        for j in range(5):  # a loop, not unrolled: less to translate in every process
            dq = ti.abs(mach[i, j] - mach[i - 1, j])
            if dq > 0.0:
                ratio = seg / dq
                v = ti.min(v, limits[2 + j] * ratio)
                a = ti.min(a, limits[7 + j] * ratio)
        if seg > 0.0:
            seg_len[i] = seg
            vlim[i] = v
            seg_acc[i] = a
        else:
            seg_len[i] = 0.0
            vlim[i] = ti.f64(ti.math.inf)
            seg_acc[i] = 0.0
        tip_len[i] = length
        # unit tip direction of segment i, stored at i - 1 (zero where the tip does not move)
        if length > zero_mm:
            unit[i - 1, 0] = dx / length
            unit[i - 1, 1] = dy / length
            unit[i - 1, 2] = dz / length
        else:
            unit[i - 1, 0] = 0.0
            unit[i - 1, 1] = 0.0
            unit[i - 1, 2] = 0.0
    # the last moving segment at or before j and the first at or after j (segment j + 1 is index j)
    ti.loop_config(serialize=True)
    for j in range(n - 1):
        p = -1
        if j > 0:
            p = prev[j - 1]
        if tip_len[j + 1] > zero_mm:
            p = j
        prev[j] = p
    ti.loop_config(serialize=True)
    for t in range(n - 1):
        j = n - 2 - t
        q = n
        if j < n - 2:
            q = nxt[j + 1]
        if tip_len[j + 1] > zero_mm:
            q = j
        nxt[j] = q
    knot_limit[0] = 0.0
    knot_limit[n - 1] = 0.0
    ti.loop_config(serialize=True)
    for k in range(1, n - 1):  # knot k joins segments k and k + 1
        lim = ti.min(vlim[k], vlim[k + 1])
        stop = move[k] != move[k + 1]
        p = prev[k - 1]
        q = nxt[k]
        if p >= 0 and q < n - 1:
            c = unit[p, 0] * unit[q, 0] + unit[p, 1] * unit[q, 1] + unit[p, 2] * unit[q, 2]
            if c < limits[13]:
                stop = True
        if stop:
            lim = ti.f64(0.0)
        knot_limit[k] = ti.min(lim, big)
        speed[k] = knot_limit[k]
    speed[0] = 0.0
    speed[n - 1] = 0.0
    _passes(seg_len, seg_acc, speed)
    seg_t[0] = 0.0
    ti.loop_config(serialize=True)
    for i in range(1, n):  # bang-cruise-bang between the knot speeds (``segment_times``)
        t = ti.f64(0.0)
        s = seg_len[i]
        if s > 0.0:
            v = vlim[i]
            a = seg_acc[i]
            u0 = speed[i - 1]
            u1 = speed[i]
            up2 = 0.5 * (u0 * u0 + u1 * u1) + a * s
            tri = up2 <= v * v
            peak = v
            d1 = (v * v - u0 * u0) / (2.0 * a)
            if tri:
                peak = ti.sqrt(up2)
                d1 = 0.5 * s + (u1 * u1 - u0 * u0) / (4.0 * a)
            d1 = ti.min(ti.max(d1, 0.0), s)
            d2 = (v * v - u1 * u1) / (2.0 * a)
            if tri:
                d2 = s - d1
            d2 = ti.min(ti.max(d2, 0.0), s - d1)
            dc = s - d1 - d2
            t = 2.0 * d1 / (peak + u0) + 2.0 * d2 / (peak + u1) + dc / peak
        seg_t[i] = t


@ti.kernel
def parabolic_blend_times(
    seg_len: ti.types.ndarray(dtype=ti.f64, ndim=1),
    seg_vel: ti.types.ndarray(dtype=ti.f64, ndim=1),
    seg_acc: ti.types.ndarray(dtype=ti.f64, ndim=1),
    corner_vel: ti.types.ndarray(dtype=ti.f64, ndim=1),
    seg_t: ti.types.ndarray(dtype=ti.f64, ndim=1),
    start_vel: ti.types.ndarray(dtype=ti.f64, ndim=1),
    end_vel: ti.types.ndarray(dtype=ti.f64, ndim=1),
):
    """LinuxCNC's planner over M moving segments (``tpath.kinematics`` "linuxcnc" model).

    seg_len (M,) > 0 planner length (mm, deg for pure rotations), seg_vel
    (M,) > 0 velocity cap, seg_acc (M,) > 0 the axis-limited acceleration.
    corner_vel (M,): the junction after segment i is tangent (LinuxCNC arc-
    blends it: neither segment turns B or C) with this speed limit when
    >= 0, a parabolic blend when < 0 (the last entry is ignored).
    Writes seg_t (M,) s, the time each segment is the planner's current one,
    start_vel (M,), its speed when it becomes current, and end_vel (M,) the
    look-ahead's final speeds (0 before a parabolic blend).

    A segment next to a parabolic blend (before or after it) runs at half
    its acceleration (``tpGetScaledAccel``). Final speeds of tangent
    junctions come from a backward pass (the look-ahead). Each segment runs
    a trapezoid from its start speed to its final speed; before a parabolic
    blend it decelerates to rest, and once below its blend velocity
    (``tpComputeBlendVelocity``: the triangle speed sqrt(a L) or the cap,
    within a blend time that reaches at most half of either segment) the
    next one starts under it and accelerates towards its own cap (LinuxCNC
    2.9 measured: segments of alternating speeds take the sum of their
    length over speed, so the next one's target is not ramped with this
    one's). Serialised loops; the twin is
    ``tpath._reference.parabolic_blend_times_reference``.
    """
    m = seg_len.shape[0]
    ti.loop_config(serialize=True)
    for j in range(m):  # backward: final speeds (end_vel) of tangent junctions
        i = m - 1 - j
        w = ti.f64(0.0)
        if i < m - 1 and corner_vel[i] >= 0.0:
            a1 = _lcnc_acc(seg_acc, corner_vel, i + 1, m)
            reach = ti.sqrt(end_vel[i + 1] * end_vel[i + 1] + 2.0 * a1 * seg_len[i + 1])
            w = ti.min(ti.min(corner_vel[i], reach), ti.min(seg_vel[i], seg_vel[i + 1]))
        end_vel[i] = w
    u = ti.f64(0.0)  # speed of the segment becoming current
    p = ti.f64(0.0)  # distance it has already covered during a parabolic blend
    ti.loop_config(serialize=True)
    for i in range(m):
        a = _lcnc_acc(seg_acc, corner_vel, i, m)
        v = seg_vel[i]
        dist = ti.max(seg_len[i] - p, 0.0)
        start_vel[i] = u
        w = ti.min(end_vel[i], ti.sqrt(u * u + 2.0 * a * dist))
        peak = u
        t = ti.f64(0.0)
        if u * u >= w * w + 2.0 * a * dist:  # at its stopping speed already: decelerate all the way
            t = 2.0 * dist / ti.max(u + w, 1e-300)
            w = ti.min(w, u)
        else:
            peak2 = a * dist + 0.5 * (u * u + w * w)
            if peak2 <= v * v:
                peak = ti.sqrt(peak2)
                t = (2.0 * peak - u - w) / a
            else:
                peak = v
                d_up = (v * v - u * u) / (2.0 * a)
                d_down = (v * v - w * w) / (2.0 * a)
                t = (v - u) / a + (dist - d_up - d_down) / v + (v - w) / a
        seg_t[i] = t
        u = 0.0
        p = 0.0
        if i + 1 < m:
            if corner_vel[i] >= 0.0:  # tangent: the speed carries over
                u = w
            else:
                a1 = _lcnc_acc(seg_acc, corner_vel, i + 1, m)
                l0 = seg_len[i]
                l1 = seg_len[i + 1]
                vr0 = ti.min(ti.sqrt(a * l0), v)
                vr1 = ti.min(ti.sqrt(a1 * l1), seg_vel[i + 1])
                t_blend = ti.min(ti.min(l0 / vr0, l1 / vr1), ti.max(vr0 / a, vr1 / a1))
                vb0 = ti.min(vr0, t_blend * a)
                vbs = ti.min(peak, vb0)  # speed of segment i when the blend starts
                overlap = vbs / a  # segment i decelerates to rest meanwhile
                # segment i + 1 accelerates from rest towards its own cap (or its triangle peak)
                cap = ti.min(seg_vel[i + 1], ti.sqrt(a1 * l1))
                un = a1 * overlap
                d = 0.5 * a1 * overlap * overlap
                if un > cap:
                    un = cap
                    d = cap * overlap - 0.5 * cap * cap / a1
                u = un
                p = ti.min(d, l1)


@ti.func
def _lcnc_acc(seg_acc: ti.template(), corner_vel: ti.template(), i: ti.i32, m: ti.i32) -> ti.f64:
    """Acceleration segment i runs at: half next to a parabolic blend (its end, its start, or the program's end)."""
    half = (i == m - 1) | (corner_vel[i] < 0.0)
    if i > 0:
        if corner_vel[i - 1] < 0.0:
            half = True
    a = seg_acc[i]
    if half:
        a = 0.5 * a
    return a


@ti.kernel
def linuxcnc_blocks(
    mach: ti.types.ndarray(dtype=ti.f64, ndim=2),
    feed: ti.types.ndarray(dtype=ti.f64, ndim=1),
    move: ti.types.ndarray(dtype=ti.i32, ndim=1),
    limits: ti.types.ndarray(dtype=ti.f64, ndim=1),
    seg_len: ti.types.ndarray(dtype=ti.f64, ndim=1),
    seg_vel: ti.types.ndarray(dtype=ti.f64, ndim=1),
    seg_acc: ti.types.ndarray(dtype=ti.f64, ndim=1),
    direction: ti.types.ndarray(dtype=ti.f64, ndim=2),
    rotary: ti.types.ndarray(dtype=ti.i32, ndim=1),
    index: ti.types.ndarray(dtype=ti.i32, ndim=1),
    corner_vel: ti.types.ndarray(dtype=ti.f64, ndim=1),
) -> ti.i32:
    """The blocks of the "linuxcnc" model (``tpath.kinematics.estimate_time``), N >= 2 points, on the CPU.

    mach (N, 5) X Y Z mm, B C deg, rounded as the G-code writes them; feed
    (N,) the G93 F words (1/min; unused in G94); move (N,) codes (2 = RAPID);
    limits (15,): feed and rapid (mm/s), five axis velocities, five axis
    accelerations, 1.02 servo periods (s), the zero axis delta, 1 for G93
    (0 for G94). Fills seg_len, seg_vel, seg_acc (N,) compacted to the M
    moving blocks (what ``linuxcnc_segments`` gives at ``index``), direction
    (N, 3), rotary (N,), index (N,) (the point each moving block goes to)
    and corner_vel (N,) (``linuxcnc_corners``); returns M, for
    ``parabolic_blend_times`` on the first M entries. Same formulas as the
    numpy functions (their twins), to the last bits of sqrt and trig.
    """
    n = mach.shape[0]
    tiny = limits[13]
    m = 0
    ti.loop_config(serialize=True)
    for i in range(1, n):
        dx = mach[i, 0] - mach[i - 1, 0]
        dy = mach[i, 1] - mach[i - 1, 1]
        dz = mach[i, 2] - mach[i - 1, 2]
        db = mach[i, 3] - mach[i - 1, 3]
        dc = mach[i, 4] - mach[i - 1, 4]
        if ti.abs(dx) < tiny:
            dx = 0.0
        if ti.abs(dy) < tiny:
            dy = 0.0
        if ti.abs(dz) < tiny:
            dz = 0.0
        if ti.abs(db) < tiny:
            db = 0.0
        if ti.abs(dc) < tiny:
            dc = 0.0
        l_xyz = ti.sqrt(dx * dx + dy * dy + dz * dz)
        l_rot = ti.sqrt(db * db + dc * dc)
        target = l_rot
        if l_xyz > 0.0:
            target = l_xyz
        if target > 0.0:
            v = limits[0]
            if limits[14] != 0.0:
                v = target * feed[i] / 60.0
            if move[i] == 2:
                v = limits[1]
            a = ti.f64(ti.math.inf)
            for j in ti.static(range(5)):
                d = ti.abs(dx)
                if j == 1:
                    d = ti.abs(dy)
                elif j == 2:
                    d = ti.abs(dz)
                elif j == 3:
                    d = ti.abs(db)
                elif j == 4:
                    d = ti.abs(dc)
                if d > 0.0:
                    ratio = target / d
                    v = ti.min(v, limits[2 + j] * ratio)
                    a = ti.min(a, limits[7 + j] * ratio)
            if l_xyz > 0.0:
                v = ti.min(v, limits[1])
            v = ti.min(v, target / limits[12])
            seg_len[m] = target
            seg_vel[m] = v
            seg_acc[m] = a
            rotary[m] = 0
            if l_rot > 0.0:
                rotary[m] = 1
            direction[m, 0] = 0.0
            direction[m, 1] = 0.0
            direction[m, 2] = 0.0
            if l_xyz > 0.0:
                direction[m, 0] = dx / l_xyz
                direction[m, 1] = dy / l_xyz
                direction[m, 2] = dz / l_xyz
            index[m] = i
            m += 1
    ti.loop_config(serialize=True)
    for k in range(m):  # the junction after block k: tangent (arc blend) or parabolic
        c = ti.f64(-1.0)
        if k + 1 < m:
            xyz0 = ti.abs(direction[k, 0]) + ti.abs(direction[k, 1]) + ti.abs(direction[k, 2])
            xyz1 = ti.abs(direction[k + 1, 0]) + ti.abs(direction[k + 1, 1]) + ti.abs(direction[k + 1, 2])
            if rotary[k] == 0 and rotary[k + 1] == 0 and xyz0 > 0.0 and xyz1 > 0.0:
                cos_phi = (direction[k, 0] * direction[k + 1, 0] + direction[k, 1] * direction[k + 1, 1]
                           + direction[k, 2] * direction[k + 1, 2])
                cos_phi = ti.min(ti.max(cos_phi, -1.0), 1.0)
                half = 0.5 * ti.acos(cos_phi)
                l_min = ti.min(seg_len[k], seg_len[k + 1])
                radius = ti.f64(ti.math.inf)
                if half > 1e-12:
                    radius = ti.min(0.5 * l_min / ti.tan(half), 0.25 * l_min / (1.0 / ti.cos(half) - 1.0))
                v = ti.f64(0.0)
                if half < 0.5 * 3.141592653589793 - 1e-9:
                    v = ti.sqrt(0.8660254037844386 * ti.min(seg_acc[k], seg_acc[k + 1]) * radius)
                c = ti.min(v, 1e30)
        corner_vel[k] = c
    return m
