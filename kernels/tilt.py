"""Per-point machine tilt search (paper Eq. 10), one thread per CC point.

For a fixed inclination beta the tool axis is
T(gamma) = (sin b cos g, sin b sin g, cos b); the kernel finds the gamma in
(-pi, pi] that minimises the angle between T and the unit normal n, i.e.
maximises f(g) = sin b (nx cos g + ny sin g) + cos b nz. It scans 16
evenly spaced angles (their cosines and sines by rotation), so the best one
lies within 11.25 degrees of the optimum, then refines it by N_NEWTON = 6 Newton steps
on f'(g) = 0 (f is a sinusoid: an error e becomes about e^3 / 3 per step,
0.2 -> 3e-3 -> 8e-9 -> 0; the last steps move gamma by an ulp at most, and
are kept so that the tool paths stay the same bits). The result
agrees with the closed form atan2(ny, nx) to ~1e-12 rad in float64.

Points whose normal has no horizontal component (|n_xy| <= pole_tol), or
whose beta is 0, have no preferred gamma: ``free`` is set to 1 there and the
host holds the previous value. Checked on x64 (CPU).
"""

import taichi as ti

N_SCAN = 16  # sample angles before the Newton refinement
N_NEWTON = 6  # Newton steps after it


@ti.kernel
def search(
    normal: ti.types.ndarray(dtype=ti.f64, ndim=2),
    beta: ti.types.ndarray(dtype=ti.f64, ndim=1),
    pole_tol: ti.f64,
    gamma: ti.types.ndarray(dtype=ti.f64, ndim=1),
    deviation: ti.types.ndarray(dtype=ti.f64, ndim=1),
    free: ti.types.ndarray(dtype=ti.u8, ndim=1),
):
    """gamma (rad) minimising angle(n, T(beta, gamma)); that angle (rad); free flag."""
    pi = ti.f64(3.141592653589793)
    for p in range(normal.shape[0]):
        nx = normal[p, 0]
        ny = normal[p, 1]
        nz = normal[p, 2]
        b = beta[p]
        sb = ti.sin(b)
        cb = ti.cos(b)
        horiz = ti.sqrt(nx * nx + ny * ny)
        best_g = ti.f64(0.0)
        if horiz > pole_tol and ti.abs(sb) > 1e-15:
            best_f = ti.f64(-3.0)
            # the sample angles by rotation (cos, sin of g_k + step) instead of libm calls
            g0 = -pi + 0.5 * (2.0 * pi / N_SCAN)
            cs = ti.cos(g0)
            sn = ti.sin(g0)
            cd = ti.cos(2.0 * pi / N_SCAN)
            sd = ti.sin(2.0 * pi / N_SCAN)
            for k in range(N_SCAN):
                f = sb * (nx * cs + ny * sn) + cb * nz
                if f > best_f:
                    best_f = f
                    best_g = g0 + ti.cast(k, ti.f64) * (2.0 * pi / N_SCAN)
                cs, sn = cs * cd - sn * sd, sn * cd + cs * sd
            for _ in ti.static(range(N_NEWTON)):
                d1 = sb * (-nx * ti.sin(best_g) + ny * ti.cos(best_g))
                d2 = -sb * (nx * ti.cos(best_g) + ny * ti.sin(best_g))
                if d2 < 0.0:
                    best_g -= d1 / d2
            # wrap to (-pi, pi]
            best_g = best_g - 2.0 * pi * ti.floor((best_g + pi) / (2.0 * pi))
            if best_g <= -pi:
                best_g += 2.0 * pi
            free[p] = 0
        else:
            free[p] = 1
        gamma[p] = best_g
        c = sb * (nx * ti.cos(best_g) + ny * ti.sin(best_g)) + cb * nz
        c = ti.min(1.0, ti.max(-1.0, c))
        deviation[p] = ti.acos(c)
