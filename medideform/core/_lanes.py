"""S-Celestial solved for many points at once: SIMD lanes across points (see ``_kernels.py``).

Each pass over the controls runs ``for control: for lane:`` with the lane loop innermost and
every per-lane quantity laid out contiguously by lane (``q[(i * 4 + a) * LANES + ln]``), so
LLVM's loop vectorizer computes LANES points' square roots, divisions and sums side by side:
no horizontal reduction at the end of a pass, and each of the ~20 sums of a Newton pass is a
vector of per-point accumulators. The per-lane algebra between passes (Jacobian, 3x3 solve,
prediction, row normalization and verification) is written the same way, branch-free, and
only the decisions (converged, descending, hand over to the scalar path) are scalar.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from medideform.core._kernels import (
    _FM,
    _PAD,
    _ball_map,
    _cold_start,
    _predict_change,
    _prefetch_write,
    _s_continuation,
    _s_fast,
    _s_newton,
    _sensitivity,
    _soa_controls,
    _store_s_row,
    _unit_row,
)

#: Points advanced together. A compile-time constant: every per-lane array is indexed with
#: this stride, so LLVM sees that the rows of one array never overlap (with a run-time stride
#: it needed a run-time check per pair of rows and gave up vectorizing). 16 = four AVX2
#: vectors: measured per pass over 32 controls x 100k points, 4 lanes did not vectorize,
#: 8 lanes 11 ms, 16 lanes 7.5 ms, 32 and 64 no better.
LANES = 16
# Sums of a full pass: G (3), sum t^2/d, the Jacobian's A (6) and b (3), dG/dp's (3 + 6).
_NACC = 22
# The first-order prediction along a lane's run is capped like a Newton step.
_MAX_PRED = 1.0
# Trust radius of a lane's Newton step (as _s_fast's max_step).
_MAX_STEP = 3.0
# Series passes (_lane_update) follow a Newton step of at most this (in y); each control's
# delta is checked as well.
_UPD_STEP = 2e-3
# |delta| up to which _lane_update's series for sqrt(1 + delta) is exact to rounding.
_DELTA_MAX = 1e-2


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _lane_directions(g, pp, vt, mask, coincident, q, near):
    """Unit directions and 1/d of every lane's point (pp: x, y, z rows of LANES) into q, and
    per lane the count of coincident controls (as _directions). ``g`` is always LANES: a
    run-time trip count keeps LLVM from unrolling the lane loop before vectorizing it."""
    m = vt.shape[1]
    for ln in range(g):
        near[ln] = 0.0
    for i in range(m):
        vx = vt[0, i]
        vy = vt[1, i]
        vz = vt[2, i]
        mk = mask[i]
        o = i * 4 * LANES
        for ln in range(g):
            dx = vx - pp[ln]
            dy = vy - pp[LANES + ln]
            dz = vz - pp[2 * LANES + ln]
            d = np.sqrt(dx * dx + dy * dy + dz * dz)
            inv = mk / d
            q[o + ln] = dx * inv
            q[o + LANES + ln] = dy * inv
            q[o + 2 * LANES + ln] = dz * inv
            q[o + 3 * LANES + ln] = inv
            near[ln] += 0.0 if inv * coincident < 1.0 else 1.0


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _lane_full(g, m, zr, am, q, tc, acc):
    """_s_full for every lane: t, R and 1/R into tc's rows 0-2 (and t into row 3 where am is
    1: the lanes still iterating), the 22 sums into acc (rows of LANES): G, sum t^2/d, A, b
    (the Jacobian) and dG/dp's sums. zr: z (3 rows) and rho."""
    for k in range(_NACC * LANES):
        acc[k] = 0.0
    for i in range(m):
        o = i * 4 * LANES
        ot = i * 4 * LANES
        for ln in range(g):
            x = q[o + ln]
            yq = q[o + LANES + ln]
            zq = q[o + 2 * LANES + ln]
            di = q[o + 3 * LANES + ln]
            rho = zr[3 * LANES + ln]
            s = x * zr[ln] + yq * zr[LANES + ln] + zq * zr[2 * LANES + ln]
            r = np.sqrt(s * s + rho)
            # As in _s_eval: one division serves t (without s + r's cancellation) and c.
            u = r + abs(s)
            h = 1.0 / (u * r)
            ti = u if s >= 0.0 else rho * r * h
            rinv = u * h
            ci = ti * rinv
            tc[ot + ln] = ti
            tc[ot + LANES + ln] = r
            # The final t (row 3) only for lanes still going: a converged lane keeps its own.
            tc[ot + 3 * LANES + ln] = ti if am[ln] > 0.0 else tc[ot + 3 * LANES + ln]
            tc[ot + 2 * LANES + ln] = rinv
            bt = ti * ti
            acc[ln] += bt * x
            acc[LANES + ln] += bt * yq
            acc[2 * LANES + ln] += bt * zq
            acc[3 * LANES + ln] += bt * di
            ct = ci * ti
            acc[4 * LANES + ln] += ct * x * x
            acc[5 * LANES + ln] += ct * x * yq
            acc[6 * LANES + ln] += ct * x * zq
            acc[7 * LANES + ln] += ct * yq * yq
            acc[8 * LANES + ln] += ct * yq * zq
            acc[9 * LANES + ln] += ct * zq * zq
            acc[10 * LANES + ln] += ci * x
            acc[11 * LANES + ln] += ci * yq
            acc[12 * LANES + ln] += ci * zq
            e = ct * di
            acc[13 * LANES + ln] += e * x
            acc[14 * LANES + ln] += e * yq
            acc[15 * LANES + ln] += e * zq
            wq = 2.0 * e * s + bt * di
            acc[16 * LANES + ln] += wq * x * x
            acc[17 * LANES + ln] += wq * x * yq
            acc[18 * LANES + ln] += wq * x * zq
            acc[19 * LANES + ln] += wq * yq * yq
            acc[20 * LANES + ln] += wq * yq * zq
            acc[21 * LANES + ln] += wq * zq * zq


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _lane_eval(g, m, zr, am, q, tc, acc):
    """_lane_full without dG/dp (its 9 sums), for the passes after a point's first."""
    for k in range(13 * LANES):
        acc[k] = 0.0
    for i in range(m):
        o = i * 4 * LANES
        ot = i * 4 * LANES
        for ln in range(g):
            x = q[o + ln]
            yq = q[o + LANES + ln]
            zq = q[o + 2 * LANES + ln]
            di = q[o + 3 * LANES + ln]
            rho = zr[3 * LANES + ln]
            s = x * zr[ln] + yq * zr[LANES + ln] + zq * zr[2 * LANES + ln]
            r = np.sqrt(s * s + rho)
            # As in _s_eval: one division serves t (without s + r's cancellation) and c.
            u = r + abs(s)
            h = 1.0 / (u * r)
            ti = u if s >= 0.0 else rho * r * h
            rinv = u * h
            ci = ti * rinv
            tc[ot + ln] = ti
            tc[ot + LANES + ln] = r
            # The final t (row 3) only for lanes still going: a converged lane keeps its own.
            tc[ot + 3 * LANES + ln] = ti if am[ln] > 0.0 else tc[ot + 3 * LANES + ln]
            tc[ot + 2 * LANES + ln] = rinv
            bt = ti * ti
            acc[ln] += bt * x
            acc[LANES + ln] += bt * yq
            acc[2 * LANES + ln] += bt * zq
            acc[3 * LANES + ln] += bt * di
            ct = ci * ti
            acc[4 * LANES + ln] += ct * x * x
            acc[5 * LANES + ln] += ct * x * yq
            acc[6 * LANES + ln] += ct * x * zq
            acc[7 * LANES + ln] += ct * yq * yq
            acc[8 * LANES + ln] += ct * yq * zq
            acc[9 * LANES + ln] += ct * zq * zq
            acc[10 * LANES + ln] += ci * x
            acc[11 * LANES + ln] += ci * yq
            acc[12 * LANES + ln] += ci * zq


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _lane_update(g, m, zr, dz, am, q, tc, acc):
    """t at z + dz for every lane without a square root or a division, from the t, R and 1/R
    of the last full pass at z (zr): with s' = s + ds and rho' = rho + drho (exact, from the
    ball map at the new y, dz rows 0-2 and drho row 3), R'^2 = R^2 (1 + delta) with
    delta = (ds (2 s + ds) + drho) / R^2, so t' = t + ds + R (sqrt(1 + delta) - 1), the root
    by its series to delta^6 (truncation 0.016 delta^7 < 2e-16 for |delta| <= _DELTA_MAX).
    t' goes to tc's row 3 (where am is 1), G and sum t'^2/d to acc's rows 0-3, and the number
    of controls with |delta| > _DELTA_MAX (or NaN) to row 4: such a lane needs an exact pass."""
    for k in range(5 * LANES):
        acc[k] = 0.0
    for i in range(m):
        o = i * 4 * LANES
        for ln in range(g):
            x = q[o + ln]
            yq = q[o + LANES + ln]
            zq = q[o + 2 * LANES + ln]
            di = q[o + 3 * LANES + ln]
            s = x * zr[ln] + yq * zr[LANES + ln] + zq * zr[2 * LANES + ln]
            ds = x * dz[ln] + yq * dz[LANES + ln] + zq * dz[2 * LANES + ln]
            ri = tc[o + 2 * LANES + ln]
            dl = (ds * (2.0 * s + ds) + dz[3 * LANES + ln]) * ri * ri
            p = dl * (
                0.5
                + dl
                * (
                    -0.125
                    + dl * (0.0625 + dl * (-0.0390625 + dl * (0.02734375 - dl * 0.0205078125)))
                )
            )
            ti = tc[o + ln] + ds + tc[o + LANES + ln] * p
            tc[o + 3 * LANES + ln] = ti if am[ln] > 0.0 else tc[o + 3 * LANES + ln]
            bt = ti * ti
            acc[ln] += bt * x
            acc[LANES + ln] += bt * yq
            acc[2 * LANES + ln] += bt * zq
            acc[3 * LANES + ln] += bt * di
            # Padding (di = 0) never counts; NaN does.
            acc[4 * LANES + ln] += 0.0 if abs(dl) * di <= _DELTA_MAX * di else 1.0


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _lane_solve(g, kl, acc, dv):
    """For every lane the step d = -K^-1 G with its K (kl) and the G in acc's rows 0-2, as
    _lane_newton leaves it in dv (rows 0-2 d, 3 |d| or infinity, 4 |G|, 5 sum t^2/d)."""
    for ln in range(g):
        k00 = kl[ln]
        k01 = kl[LANES + ln]
        k02 = kl[2 * LANES + ln]
        k10 = kl[3 * LANES + ln]
        k11 = kl[4 * LANES + ln]
        k12 = kl[5 * LANES + ln]
        k20 = kl[6 * LANES + ln]
        k21 = kl[7 * LANES + ln]
        k22 = kl[8 * LANES + ln]
        g0 = acc[ln]
        g1 = acc[LANES + ln]
        g2 = acc[2 * LANES + ln]
        c00 = k11 * k22 - k12 * k21
        c01 = k12 * k20 - k10 * k22
        c02 = k10 * k21 - k11 * k20
        det = k00 * c00 + k01 * c01 + k02 * c02
        scale = (
            abs(k00)
            + abs(k01)
            + abs(k02)
            + abs(k10)
            + abs(k11)
            + abs(k12)
            + abs(k20)
            + abs(k21)
            + abs(k22)
        )
        inv = -1.0 / det
        d0 = (g0 * c00 + g1 * (k02 * k21 - k01 * k22) + g2 * (k01 * k12 - k02 * k11)) * inv
        d1 = (g0 * c01 + g1 * (k00 * k22 - k02 * k20) + g2 * (k02 * k10 - k00 * k12)) * inv
        d2 = (g0 * c02 + g1 * (k01 * k20 - k00 * k21) + g2 * (k00 * k11 - k01 * k10)) * inv
        ok = abs(det) > 1e-300 and abs(det) > 1e-15 * scale * scale * scale
        dv[ln] = d0
        dv[LANES + ln] = d1
        dv[2 * LANES + ln] = d2
        dv[3 * LANES + ln] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) if ok else np.inf
        dv[4 * LANES + ln] = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        dv[5 * LANES + ln] = acc[3 * LANES + ln]


@njit(cache=True, error_model="numpy", nogil=True, inline="always")
def _lane_sens(ln, acc, z0, z1, z2, sw, keep, sl):
    """dG/dp at fixed y of lane ln (sl, 9 rows, row-major) from _lane_full's last 9 sums
    (left as they are where ``keep``)."""
    p0 = acc[13 * LANES + ln]
    p1 = acc[14 * LANES + ln]
    p2 = acc[15 * LANES + ln]
    e01 = acc[17 * LANES + ln]
    e02 = acc[18 * LANES + ln]
    e12 = acc[20 * LANES + ln]
    sl[ln] = sl[ln] if keep else acc[16 * LANES + ln] - 2.0 * p0 * z0 - sw
    sl[LANES + ln] = sl[LANES + ln] if keep else e01 - 2.0 * p0 * z1
    sl[2 * LANES + ln] = sl[2 * LANES + ln] if keep else e02 - 2.0 * p0 * z2
    sl[3 * LANES + ln] = sl[3 * LANES + ln] if keep else e01 - 2.0 * p1 * z0
    sl[4 * LANES + ln] = sl[4 * LANES + ln] if keep else acc[19 * LANES + ln] - 2.0 * p1 * z1 - sw
    sl[5 * LANES + ln] = sl[5 * LANES + ln] if keep else e12 - 2.0 * p1 * z2
    sl[6 * LANES + ln] = sl[6 * LANES + ln] if keep else e02 - 2.0 * p2 * z0
    sl[7 * LANES + ln] = sl[7 * LANES + ln] if keep else e12 - 2.0 * p2 * z1
    sl[8 * LANES + ln] = sl[8 * LANES + ln] if keep else acc[21 * LANES + ln] - 2.0 * p2 * z2 - sw


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _lane_newton(g, acc, zr, am, yl, fl, ccl, kl, sl, dv, with_sens):
    """From a full pass's sums, for every lane: dG/dy (kl, 9 rows, row-major) and dG/dp (sl)
    as _s_full leaves them (K only where am is 1: a converged lane keeps the K of its solution),
    the Newton step d = -K^-1 G by Cramer's rule (dv rows 0-2), its
    length (row 3; infinity when K is singular, as _solve3 refuses) and |G| and sum t^2/d
    (rows 4, 5). Branch-free, so it vectorizes across lanes like the passes."""
    for ln in range(g):
        y0 = yl[ln]
        y1 = yl[LANES + ln]
        y2 = yl[2 * LANES + ln]
        z0 = zr[ln]
        z1 = zr[LANES + ln]
        z2 = zr[2 * LANES + ln]
        f = fl[ln]
        cc = ccl[ln]
        a00 = acc[4 * LANES + ln]
        a01 = acc[5 * LANES + ln]
        a02 = acc[6 * LANES + ln]
        a11 = acc[7 * LANES + ln]
        a12 = acc[8 * LANES + ln]
        a22 = acc[9 * LANES + ln]
        b0 = acc[10 * LANES + ln]
        b1 = acc[11 * LANES + ln]
        b2 = acc[12 * LANES + ln]
        j00 = 2.0 * (a00 - b0 * z0)
        j01 = 2.0 * (a01 - b0 * z1)
        j02 = 2.0 * (a02 - b0 * z2)
        j10 = 2.0 * (a01 - b1 * z0)
        j11 = 2.0 * (a11 - b1 * z1)
        j12 = 2.0 * (a12 - b1 * z2)
        j20 = 2.0 * (a02 - b2 * z0)
        j21 = 2.0 * (a12 - b2 * z1)
        j22 = 2.0 * (a22 - b2 * z2)
        jy0 = cc * (j00 * y0 + j01 * y1 + j02 * y2)
        jy1 = cc * (j10 * y0 + j11 * y1 + j12 * y2)
        jy2 = cc * (j20 * y0 + j21 * y1 + j22 * y2)
        k00 = f * j00 + jy0 * y0
        k01 = f * j01 + jy0 * y1
        k02 = f * j02 + jy0 * y2
        k10 = f * j10 + jy1 * y0
        k11 = f * j11 + jy1 * y1
        k12 = f * j12 + jy1 * y2
        k20 = f * j20 + jy2 * y0
        k21 = f * j21 + jy2 * y1
        k22 = f * j22 + jy2 * y2
        kl[ln] = k00 if am[ln] > 0.0 else kl[ln]
        kl[LANES + ln] = k01 if am[ln] > 0.0 else kl[LANES + ln]
        kl[2 * LANES + ln] = k02 if am[ln] > 0.0 else kl[2 * LANES + ln]
        kl[3 * LANES + ln] = k10 if am[ln] > 0.0 else kl[3 * LANES + ln]
        kl[4 * LANES + ln] = k11 if am[ln] > 0.0 else kl[4 * LANES + ln]
        kl[5 * LANES + ln] = k12 if am[ln] > 0.0 else kl[5 * LANES + ln]
        kl[6 * LANES + ln] = k20 if am[ln] > 0.0 else kl[6 * LANES + ln]
        kl[7 * LANES + ln] = k21 if am[ln] > 0.0 else kl[7 * LANES + ln]
        kl[8 * LANES + ln] = k22 if am[ln] > 0.0 else kl[8 * LANES + ln]
        sw = acc[3 * LANES + ln]
        if with_sens:
            _lane_sens(ln, acc, z0, z1, z2, sw, am[ln] == 0.0, sl)
        g0 = acc[ln]
        g1 = acc[LANES + ln]
        g2 = acc[2 * LANES + ln]
        # _solve3 on K d = -G.
        c00 = k11 * k22 - k12 * k21
        c01 = k12 * k20 - k10 * k22
        c02 = k10 * k21 - k11 * k20
        det = k00 * c00 + k01 * c01 + k02 * c02
        scale = (
            abs(k00)
            + abs(k01)
            + abs(k02)
            + abs(k10)
            + abs(k11)
            + abs(k12)
            + abs(k20)
            + abs(k21)
            + abs(k22)
        )
        inv = -1.0 / det
        d0 = (g0 * c00 + g1 * (k02 * k21 - k01 * k22) + g2 * (k01 * k12 - k02 * k11)) * inv
        d1 = (g0 * c01 + g1 * (k00 * k22 - k02 * k20) + g2 * (k02 * k10 - k00 * k12)) * inv
        d2 = (g0 * c02 + g1 * (k01 * k20 - k00 * k21) + g2 * (k00 * k11 - k01 * k10)) * inv
        ok = abs(det) > 1e-300 and abs(det) > 1e-15 * scale * scale * scale
        dv[ln] = d0
        dv[LANES + ln] = d1
        dv[2 * LANES + ln] = d2
        dv[3 * LANES + ln] = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2) if ok else np.inf
        dv[4 * LANES + ln] = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
        dv[5 * LANES + ln] = sw


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _lane_jac(g, kl, sl, jl):
    """_sensitivity for every lane: dy/dp = -K^-1 (dG/dp) (jl, 9 rows, row-major), NaN where
    K is singular (as _solve3 refuses). Branch-free, so it vectorizes."""
    for ln in range(g):
        k00 = kl[ln]
        k01 = kl[LANES + ln]
        k02 = kl[2 * LANES + ln]
        k10 = kl[3 * LANES + ln]
        k11 = kl[4 * LANES + ln]
        k12 = kl[5 * LANES + ln]
        k20 = kl[6 * LANES + ln]
        k21 = kl[7 * LANES + ln]
        k22 = kl[8 * LANES + ln]
        c00 = k11 * k22 - k12 * k21
        c01 = k12 * k20 - k10 * k22
        c02 = k10 * k21 - k11 * k20
        det = k00 * c00 + k01 * c01 + k02 * c02
        scale = (
            abs(k00)
            + abs(k01)
            + abs(k02)
            + abs(k10)
            + abs(k11)
            + abs(k12)
            + abs(k20)
            + abs(k21)
            + abs(k22)
        )
        ok = abs(det) > 1e-300 and abs(det) > 1e-15 * scale * scale * scale
        inv = -1.0 / det if ok else np.nan
        i00 = c00 * inv
        i01 = (k02 * k21 - k01 * k22) * inv
        i02 = (k01 * k12 - k02 * k11) * inv
        i10 = c01 * inv
        i11 = (k00 * k22 - k02 * k20) * inv
        i12 = (k02 * k10 - k00 * k12) * inv
        i20 = c02 * inv
        i21 = (k01 * k20 - k00 * k21) * inv
        i22 = (k00 * k11 - k01 * k10) * inv
        for c in range(3):
            s0 = sl[c * LANES + ln]
            s1 = sl[(3 + c) * LANES + ln]
            s2 = sl[(6 + c) * LANES + ln]
            jl[c * LANES + ln] = i00 * s0 + i01 * s1 + i02 * s2
            jl[(3 + c) * LANES + ln] = i10 * s0 + i11 * s1 + i12 * s2
            jl[(6 + c) * LANES + ln] = i20 * s0 + i21 * s1 + i22 * s2


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _lane_predict(g, pp, prev, kl, sl, yl, yp):
    """Every lane's first-order prediction at its new point pp from its solution yl at prev:
    yp = yl + e with K e = -(dG/dp)(pp - prev) (Cramer's rule), e dropped when K is singular
    or |e| >= _MAX_PRED (capped like a Newton step). Branch-free, so it vectorizes."""
    for ln in range(g):
        dp0 = pp[ln] - prev[ln]
        dp1 = pp[LANES + ln] - prev[LANES + ln]
        dp2 = pp[2 * LANES + ln] - prev[2 * LANES + ln]
        v0 = sl[ln] * dp0 + sl[LANES + ln] * dp1 + sl[2 * LANES + ln] * dp2
        v1 = sl[3 * LANES + ln] * dp0 + sl[4 * LANES + ln] * dp1 + sl[5 * LANES + ln] * dp2
        v2 = sl[6 * LANES + ln] * dp0 + sl[7 * LANES + ln] * dp1 + sl[8 * LANES + ln] * dp2
        k00 = kl[ln]
        k01 = kl[LANES + ln]
        k02 = kl[2 * LANES + ln]
        k10 = kl[3 * LANES + ln]
        k11 = kl[4 * LANES + ln]
        k12 = kl[5 * LANES + ln]
        k20 = kl[6 * LANES + ln]
        k21 = kl[7 * LANES + ln]
        k22 = kl[8 * LANES + ln]
        c00 = k11 * k22 - k12 * k21
        c01 = k12 * k20 - k10 * k22
        c02 = k10 * k21 - k11 * k20
        det = k00 * c00 + k01 * c01 + k02 * c02
        scale = (
            abs(k00)
            + abs(k01)
            + abs(k02)
            + abs(k10)
            + abs(k11)
            + abs(k12)
            + abs(k20)
            + abs(k21)
            + abs(k22)
        )
        inv = -1.0 / det
        e0 = (v0 * c00 + v1 * (k02 * k21 - k01 * k22) + v2 * (k01 * k12 - k02 * k11)) * inv
        e1 = (v0 * c01 + v1 * (k00 * k22 - k02 * k20) + v2 * (k02 * k10 - k00 * k12)) * inv
        e2 = (v0 * c02 + v1 * (k01 * k20 - k00 * k21) + v2 * (k00 * k11 - k01 * k10)) * inv
        ok = (
            abs(det) > 1e-300
            and abs(det) > 1e-15 * scale * scale * scale
            and e0 * e0 + e1 * e1 + e2 * e2 < _MAX_PRED * _MAX_PRED
        )
        yp[ln] = yl[ln] + e0 if ok else yl[ln]
        yp[LANES + ln] = yl[LANES + ln] + e1 if ok else yl[LANES + ln]
        yp[2 * LANES + ln] = yl[2 * LANES + ln] + e2 if ok else yl[2 * LANES + ln]


@njit(cache=True, error_model="numpy", nogil=True)
def _lane_unpack(ln, m, q, qx, qy, qz, inv_d):
    """Lane ln's directions as the contiguous arrays the scalar solvers take."""
    for i in range(m):
        o = i * 4 * LANES
        qx[i] = q[o + ln]
        qy[i] = q[o + LANES + ln]
        qz[i] = q[o + 2 * LANES + ln]
        inv_d[i] = q[o + 3 * LANES + ln]


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _lane_rows(g, n, q, tc, vt, pp, abuf, ev):
    """_store_s_row for every lane at once: the normalized row from the lane's final t (tc's
    row 3) into abuf (by control, then lane) and |sum a_i v_i - p| recomputed from the row
    itself into ev's first row (NaN when a weight is negative or not a number)."""
    for ln in range(g):
        ev[ln] = 0.0
        ev[LANES + ln] = 0.0
        ev[2 * LANES + ln] = 0.0
        ev[3 * LANES + ln] = 0.0
        ev[4 * LANES + ln] = 0.0
    for i in range(n):
        o = i * 4 * LANES
        for ln in range(g):
            ti = tc[o + 3 * LANES + ln]
            ev[4 * LANES + ln] += ti * ti * q[o + 3 * LANES + ln]
    for ln in range(g):
        ev[5 * LANES + ln] = 1.0 / ev[4 * LANES + ln]
    for i in range(n):
        o = i * 4 * LANES
        vx = vt[0, i]
        vy = vt[1, i]
        vz = vt[2, i]
        for ln in range(g):
            ti = tc[o + 3 * LANES + ln]
            a = ti * ti * q[o + 3 * LANES + ln] * ev[5 * LANES + ln]
            ev[3 * LANES + ln] += 0.0 if a >= 0.0 else 1.0
            ev[ln] += a * vx
            ev[LANES + ln] += a * vy
            ev[2 * LANES + ln] += a * vz
            abuf[i * LANES + ln] = a
    for ln in range(g):
        e0 = ev[ln] - pp[ln]
        e1 = ev[LANES + ln] - pp[LANES + ln]
        e2 = ev[2 * LANES + ln] - pp[2 * LANES + ln]
        e = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        ev[ln] = e if ev[3 * LANES + ln] == 0.0 else np.nan


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def s_celestial_lanes(
    points,
    order,
    start,
    stop,
    controls,
    tol,
    coincident,
    run,
    y_init,
    j_init,
    use_init,
    y_out,
    j_out,
    lane_max_steps,
    min_active,
    warm_max_iter,
    max_iter,
    max_backtrack,
    out,
    status,
    iters,
    err,
):
    """S-Celestial rows of the points at positions start:stop of ``order`` (as
    _kernels.s_celestial_rows with ``warm``), LANES at a time.

    Positions are cut into blocks of LANES * ``run``; within a block lane ln walks its own
    consecutive stretch of the space-filling curve, so each point starts from the first-order
    prediction of its predecessor's solution (dy = -K^-1 (dG/dp) dp), as in the scalar kernel;
    with ``use_init`` from its own ``y_init`` corrected by the change its predecessor saw
    (_predict_change), and then straight to series passes (its start is ~100x closer).
    The lanes run Newton in lock-step: an exact pass at the start (with dG/dp), a second exact
    one (without), then series passes (_lane_update: t without a square root or a division)
    with chord steps while every lane still going is close to its last exact pass. When only
    ``min_active`` lanes or fewer still iterate, or a lane's Newton step does not descend,
    leaves the trust radius or exceeds ``lane_max_steps``, the scalar path finishes that lane
    (_s_fast from where it is, robust Newton from its start, the linearized cold start,
    continuation). Every row is normalized and verified from its stored values as always
    (_lane_rows is _store_s_row for all lanes at once).
    """
    n = controls.shape[0]
    total = stop - start
    per_block = LANES * run
    nblocks = (total + per_block - 1) // per_block
    cx = cy = cz = 0.0
    for i in range(n):
        cx += controls[i, 0] / n
        cy += controls[i, 1] / n
        cz += controls[i, 2] / n
    vt, mask = _soa_controls(controls, _PAD)
    mp = vt.shape[1]
    want_jac = j_out.shape[0] > 0
    for b in prange(nblocks):
        b0 = start + b * per_block
        b1 = min(stop, b0 + per_block)
        chain = (b1 - b0 + LANES - 1) // LANES
        # Lane data, by lane (stride LANES).
        pp = np.empty(3 * LANES)
        near = np.empty(LANES)
        q = np.empty(4 * mp * LANES)
        tc = np.empty(4 * mp * LANES)
        acc = np.empty(_NACC * LANES)
        zr = np.empty(4 * LANES)
        dz = np.zeros(4 * LANES)
        dv = np.zeros(6 * LANES)
        yp = np.zeros(3 * LANES)
        jl = np.full(9 * LANES, np.nan)  # dy/dp of each lane's last solution
        kp = np.zeros(LANES, dtype=np.int64)  # and its position
        # Per-lane state (scalar phase).
        yl = np.zeros(3 * LANES)
        ys = np.zeros(3 * LANES)
        fl = np.ones(LANES)
        ccl = np.zeros(LANES)
        kl = np.zeros(9 * LANES)
        sl = np.zeros(9 * LANES)
        gprev = np.zeros(LANES)
        steps = np.zeros(LANES, dtype=np.int64)
        pos = np.zeros(LANES, dtype=np.int64)
        active = np.zeros(LANES, dtype=np.bool_)
        failed = np.zeros(LANES, dtype=np.bool_)
        handoff = np.zeros(LANES, dtype=np.bool_)
        conv = np.zeros(LANES, dtype=np.bool_)
        hasstart = np.zeros(LANES, dtype=np.bool_)  # started from a solution, not cold
        am = np.zeros(LANES)
        abuf = np.empty(mp * LANES)
        ev = np.empty(6 * LANES)
        upd = np.zeros(LANES, dtype=np.bool_)
        warm = np.zeros(LANES, dtype=np.bool_)
        prev = np.zeros(3 * LANES)  # the point each lane's warm state belongs to
        # Scalar scratch for the fallback path.
        qx = np.empty(mp)
        qy = np.empty(mp)
        qz = np.empty(mp)
        inv_d = np.empty(mp)
        t = np.empty(mp)
        c = np.empty(mp)
        ri = np.empty(mp)
        kbuf = np.empty((2, 9))
        sens = np.zeros(10)
        y = np.zeros(3)
        jn = np.empty(9)
        for a in range(3):
            for ln in range(LANES):
                pp[a * LANES + ln] = points[b0, a]
        for j in range(chain):
            # --- each lane's point, its directions, and its start ---
            for ln in range(LANES):
                pos[ln] = b0 + ln * chain + j
                active[ln] = False
                failed[ln] = False
                handoff[ln] = False
                conv[ln] = False
                if pos[ln] < b1:
                    for a in range(3):
                        pp[a * LANES + ln] = points[pos[ln], a]
                # The rows of the lanes' next points, written after this step's passes:
                # fetched for writing now, as in the scalar kernel (they are scattered).
                if pos[ln] + 1 < b1 and j + 1 < chain:
                    ahead = order[pos[ln] + 1]
                    for i in range(0, n, 8):  # 8 doubles per 64-byte line
                        _prefetch_write(out, ahead, i)
                    _prefetch_write(out, ahead, n - 1)
            _lane_directions(LANES, pp, vt, mask, coincident, q, near)
            _lane_predict(LANES, pp, prev, kl, sl, yl, yp)
            for ln in range(LANES):
                if pos[ln] >= b1:
                    continue
                k = order[pos[ln]]
                if near[ln] > 0.0:
                    hit = 0
                    best = q[3 * LANES + ln]
                    for i in range(1, mp):
                        v = q[(i * 4 + 3) * LANES + ln]
                        if v > best:
                            best = v
                            hit = i
                    _unit_row(k, hit, out, status, iters, err)
                    for a in range(3):
                        y_out[pos[ln], a] = np.nan
                    if want_jac:
                        for a in range(9):
                            j_out[pos[ln], a] = np.nan
                    continue
                pj = pos[ln]
                if use_init and not (
                    np.isfinite(y_init[pj, 0])
                    and np.isfinite(y_init[pj, 1])
                    and np.isfinite(y_init[pj, 2])
                ):
                    cold = True
                elif use_init:
                    # Its own old solution plus the change its predecessor in the lane saw.
                    cold = False
                    y[0], y[1], y[2] = y_init[pj, 0], y_init[pj, 1], y_init[pj, 2]
                    if warm[ln]:
                        for a in range(9):
                            jn[a] = jl[a * LANES + ln]
                        dp0 = pp[ln] - prev[ln]
                        dp1 = pp[LANES + ln] - prev[LANES + ln]
                        dp2 = pp[2 * LANES + ln] - prev[2 * LANES + ln]
                        _predict_change(y, dp0, dp1, dp2, jn, y_init, j_init, y_out, kp[ln])
                    yl[ln], yl[LANES + ln], yl[2 * LANES + ln] = y[0], y[1], y[2]
                elif warm[ln]:
                    cold = False
                    for a in range(3):
                        yl[a * LANES + ln] = yp[a * LANES + ln]
                else:
                    cold = True
                hasstart[ln] = not cold
                if cold:
                    _lane_unpack(ln, mp, q, qx, qy, qz, inv_d)
                    _cold_start(qx, qy, qz, y)
                    yl[ln], yl[LANES + ln], yl[2 * LANES + ln] = y[0], y[1], y[2]
                for a in range(3):
                    ys[3 * ln + a] = yl[a * LANES + ln]
                active[ln] = True
                steps[ln] = 0
            # --- Newton in lock-step ---
            full = True
            first = True
            second = False
            while True:
                nact = 0
                for ln in range(LANES):
                    nact += 1 if active[ln] else 0
                if nact == 0:
                    break
                if nact <= min_active:
                    # A pass costs as much for one lane as for all: the last few finish in
                    # the scalar path, from where they are.
                    for ln in range(LANES):
                        if active[ln]:
                            active[ln] = False
                            handoff[ln] = True
                    break
                for ln in range(LANES):
                    am[ln] = 1.0 if active[ln] else 0.0
                if full:
                    for ln in range(LANES):
                        if not active[ln]:
                            continue
                        y0, y1, y2 = yl[ln], yl[LANES + ln], yl[2 * LANES + ln]
                        rho, f, cc = _ball_map(y0 * y0 + y1 * y1 + y2 * y2)
                        fl[ln] = f
                        ccl[ln] = cc
                        zr[ln] = y0 * f
                        zr[LANES + ln] = y1 * f
                        zr[2 * LANES + ln] = y2 * f
                        zr[3 * LANES + ln] = rho
                    # dG/dp (for the next point's prediction) only in a point's first pass:
                    # it changes little over the point's last steps, and costs 9 of 22 sums.
                    if first:
                        _lane_full(LANES, mp, zr, am, q, tc, acc)
                    else:
                        _lane_eval(LANES, mp, zr, am, q, tc, acc)
                    _lane_newton(LANES, acc, zr, am, yl, fl, ccl, kl, sl, dv, first)
                    first = False
                else:
                    # Every lane still going is near the y of its last full pass: t there
                    # from the series, and a chord step with that pass's Jacobian.
                    for ln in range(LANES):
                        if not active[ln]:
                            continue
                        y0, y1, y2 = yl[ln], yl[LANES + ln], yl[2 * LANES + ln]
                        rho, f, cc = _ball_map(y0 * y0 + y1 * y1 + y2 * y2)
                        dz[ln] = y0 * f - zr[ln]
                        dz[LANES + ln] = y1 * f - zr[LANES + ln]
                        dz[2 * LANES + ln] = y2 * f - zr[2 * LANES + ln]
                        dz[3 * LANES + ln] = rho - zr[3 * LANES + ln]
                    _lane_update(LANES, mp, zr, dz, am, q, tc, acc)
                    _lane_solve(LANES, kl, acc, dv)
                for ln in range(LANES):
                    if not active[ln]:
                        continue
                    if not full and acc[4 * LANES + ln] > 0.0:
                        upd[ln] = False  # too far for the series: an exact pass at y
                        continue
                    gn = dv[4 * LANES + ln]
                    sw = dv[5 * LANES + ln]
                    if gn <= tol * sw:
                        # Converged: t stays in tc's row 3 (later passes leave it), K and
                        # dG/dp for the next prediction.
                        active[ln] = False
                        conv[ln] = True
                        continue
                    if steps[ln] > 0 and not gn < gprev[ln]:
                        active[ln] = False
                        # After a full pass Newton did not descend (restart from the start);
                        # after a chord step the scalar path goes on from y.
                        failed[ln] = full
                        handoff[ln] = not full
                        continue
                    if steps[ln] >= lane_max_steps:
                        active[ln] = False
                        handoff[ln] = True
                        continue
                    dn = dv[3 * LANES + ln]
                    if not dn <= _MAX_STEP:
                        active[ln] = False
                        failed[ln] = True
                        continue
                    gprev[ln] = gn
                    steps[ln] += 1
                    yl[ln] += dv[ln]
                    yl[LANES + ln] += dv[LANES + ln]
                    yl[2 * LANES + ln] += dv[2 * LANES + ln]
                    if full:
                        upd[ln] = dn <= _UPD_STEP
                nupd = 0
                nfull = 0
                for ln in range(LANES):
                    if active[ln]:
                        if upd[ln]:
                            nupd += 1
                        else:
                            nfull += 1
                # Series passes (no square root, no division) while few lanes need an
                # exact one: those few go on in the scalar path.
                # The second pass is exact too: a chord step from the predicted start converges
                # too slowly (measured: 2.75 series passes per point instead of 1.1).
                full = not (nupd > 0 and nfull <= min_active) or not (second or use_init)
                second = True
                if not full:
                    for ln in range(LANES):
                        if active[ln] and not upd[ln]:
                            active[ln] = False
                            handoff[ln] = True
            # --- rows, and the scalar path for the lanes that did not converge ---
            _lane_rows(LANES, n, q, tc, vt, pp, abuf, ev)
            if want_jac or use_init:
                _lane_jac(LANES, kl, sl, jl)
            for ln in range(LANES):
                if pos[ln] >= b1 or near[ln] > 0.0:
                    continue
                k = order[pos[ln]]
                px, py, pz = pp[ln], pp[LANES + ln], pp[2 * LANES + ln]
                if conv[ln]:
                    for i in range(n):
                        out[k, i] = abuf[i * LANES + ln]
                    err[k] = ev[ln]
                    status[k] = 1
                    iters[k] = steps[ln]
                    ok = True
                    for a in range(9):
                        jn[a] = jl[a * LANES + ln]
                else:
                    _lane_unpack(ln, mp, q, qx, qy, qz, inv_d)
                    used = steps[ln]
                    ok = False
                    if handoff[ln]:
                        y[0], y[1], y[2] = yl[ln], yl[LANES + ln], yl[2 * LANES + ln]
                        ok, more = _s_fast(
                            y, qx, qy, qz, inv_d, t, c, ri, kbuf, sens, tol, warm_max_iter, False
                        )
                        used += more
                    if not ok and hasstart[ln]:
                        y[0], y[1], y[2] = ys[3 * ln], ys[3 * ln + 1], ys[3 * ln + 2]
                        ok, more = _s_newton(
                            y,
                            qx,
                            qy,
                            qz,
                            inv_d,
                            t,
                            kbuf,
                            tol,
                            warm_max_iter,
                            max_backtrack,
                            False,
                            sens,
                        )
                        used += more
                    if not ok:
                        _cold_start(qx, qy, qz, y)
                        ok, more = _s_fast(
                            y, qx, qy, qz, inv_d, t, c, ri, kbuf, sens, tol, max_iter, False
                        )
                        used += more
                        if not ok:
                            _cold_start(qx, qy, qz, y)
                            ok, more = _s_newton(
                                y,
                                qx,
                                qy,
                                qz,
                                inv_d,
                                t,
                                kbuf,
                                tol,
                                max_iter,
                                max_backtrack,
                                False,
                                sens,
                            )
                            used += more
                    if not ok:
                        ok, more = _s_continuation(
                            px,
                            py,
                            pz,
                            cx,
                            cy,
                            cz,
                            vt,
                            mask,
                            coincident,
                            qx,
                            qy,
                            qz,
                            inv_d,
                            t,
                            kbuf,
                            y,
                            tol,
                            max_iter,
                            max_backtrack,
                        )
                        used += more
                    _store_s_row(k, t, inv_d, n, vt, px, py, pz, out, err)
                    status[k] = 1 if ok else 0
                    iters[k] = used
                    yl[ln], yl[LANES + ln], yl[2 * LANES + ln] = y[0], y[1], y[2]
                    good = ok and sens[9] == 1.0
                    if good:
                        for a in range(9):
                            kl[a * LANES + ln] = kbuf[0, a]
                            sl[a * LANES + ln] = sens[a]
                    else:
                        # No Jacobian to predict from: the next point starts from this
                        # solution as it is.
                        for a in range(9):
                            sl[a * LANES + ln] = 0.0
                            kl[a * LANES + ln] = 1.0 if a % 4 == 0 else 0.0
                    if want_jac or use_init:
                        _sensitivity(good, kbuf[0], sens, jn)
                if use_init:
                    for a in range(9):
                        jl[a * LANES + ln] = jn[a] if ok else np.nan
                    kp[ln] = pos[ln]
                warm[ln] = ok
                prev[ln], prev[LANES + ln], prev[2 * LANES + ln] = px, py, pz
                for a in range(3):
                    y_out[pos[ln], a] = yl[a * LANES + ln]
                if want_jac:
                    for a in range(9):
                        j_out[pos[ln], a] = jn[a]
