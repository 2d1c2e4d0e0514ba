"""numba kernels of the Celestial solvers (one point per loop iteration, 3x3 algebra by hand).

S-Celestial is solved in a smooth form of the paper's section 4 (the wrapping sphere rescaled to
unit size): it becomes a unit sphere centred at ``z`` (|z| < 1), ray lengths
``t_i = s_i + sqrt(s_i^2 + rho)`` with
``s_i = q_i . z`` and ``rho = 1 - |z|^2``, and ``beta_i = t_i^2``. Newton runs in ``y`` with
``z = tanh(|y|) y / |y|``, so the open ball is all of R^3 and no step can leave it, and
``rho = 1 / cosh(|y|)^2`` is computed from ``y`` directly, which keeps it exact where the
solution runs towards the boundary of the ball (points near the controls' hull).

Why tanh rather than the algebraic map ``y / sqrt(1 + |y|^2)``: near a hull face the smallest
weights scale like ``rho^2``. With the algebraic map that is a power of ``|y|`` and Newton crawls
(``|y|`` grows by ~25% per step: 39 iterations at barycentric 1e-8, none converging past 1e-7);
with tanh it is an exponential of ``|y|``, for which Newton is fast, as it is for T-Celestial.

Warm starts along the space-filling curve go one step further than "start from the
neighbour's solution": the neighbour's last (residual-only) pass also yields dG/dp, so the next
point starts from the first-order prediction y + dy with K dy = -(dG/dp) dp, and takes its first
step with the neighbour's Jacobian K (a residual-only pass), computing its own only when that
step does not descend. Mean iterations on the 100k sphere went from 3.07 to 2.73. Every such
start is capped and falls back to the linearized cold start, and every row is verified.

Every kernel writes, for each point, its normalized row, a status (1 converged, 0 not) and the
iteration count. The caller verifies every row again before returning anything.

The warm-started solve and the incremental one (``start=state``) run in ``_lanes.py``: 16
points at a time, SIMD across points rather than across controls. With ~30 controls a pass
vectorized over controls is 8 AVX2 iterations followed by horizontal reductions of up to 22
sums (about 26 cycles per point and control); across points every sum stays a vector of 16
per-point sums, and one pass costs about half as much. The points of a block are split into
16 consecutive runs of the curve, one per lane, so each point still starts from its
predecessor's prediction; the lanes iterate in lock-step (an exact pass with dG/dp at the
start, an exact one without, then passes that take t from its series around the last exact
pass, without square root or division), and the last few lanes of a group, and any lane that
leaves the common case, are finished by this module's scalar path. The kernels here remain
the reference and the path of cold solves (``warm_start=False``).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic

_BIG = 1e300
#: Rows ahead whose output lines are prefetched for writing (rows go to scattered places).
_PREFETCH_AHEAD = 6


@intrinsic
def _prefetch_write(typingctx, arr, i, j):
    """Hint the CPU to fetch the cache line of ``arr[i, j]`` for writing (LLVM's prefetch):
    the S kernel writes each row where its point is, far from the previous one, and the
    line's read-for-ownership otherwise stalls the solve of the next point."""
    sig = types.void(arr, i, j)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1], args[2]])
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0")
        # rw = 1 (write), locality = 3 (keep), cache type = 1 (data)
        args_ = [builder.bitcast(ptr, i8p), ir.Constant(i32, 1), ir.Constant(i32, 3)]
        builder.call(fn, args_ + [ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


# Controls are padded to a multiple of this (AVX2 holds 4 doubles; 8 also suits AVX-512).
_PAD = 8
# _s_fast takes the last Newton step to first order only when the step is below this (in y):
# the rows' error is then O(step^2) ~ 1e-12, where a test on |G| alone (which only sees the
# three reproduced coordinates) let weights differ from the exact ones by 2e-10.
_LIN_STEP = 1e-6
# Reassociation and contraction let LLVM vectorize the sums over controls (SIMD sqrt and
# division); no flag that assumes away NaN or infinity, which the row checks rely on.
_FM = {"reassoc", "contract"}


@njit(cache=True, error_model="numpy", nogil=True, inline="always")
def _solve3(a00, a01, a02, a10, a11, a12, a20, a21, a22, b0, b1, b2):
    """x with A x = b by Cramer's rule; ok=False when A is (numerically) singular."""
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    scale = (
        abs(a00)
        + abs(a01)
        + abs(a02)
        + abs(a10)
        + abs(a11)
        + abs(a12)
        + abs(a20)
        + abs(a21)
        + abs(a22)
    )
    if not (abs(det) > 1e-300 and abs(det) > 1e-15 * scale * scale * scale):
        return 0.0, 0.0, 0.0, False
    inv = 1.0 / det
    x0 = (b0 * c00 + b1 * (a02 * a21 - a01 * a22) + b2 * (a01 * a12 - a02 * a11)) * inv
    x1 = (b0 * c01 + b1 * (a00 * a22 - a02 * a20) + b2 * (a02 * a10 - a00 * a12)) * inv
    x2 = (b0 * c02 + b1 * (a01 * a20 - a00 * a21) + b2 * (a00 * a11 - a01 * a10)) * inv
    return x0, x1, x2, True


@njit(cache=True, error_model="numpy", nogil=True, inline="always")
def _ball_map(yy):
    """For z = tanh(r) y / r (r = |y|, yy = r^2): rho = 1 - |z|^2, f = tanh(r) / r and cc with
    dz/dy = f I + cc y y^T (cc = (rho - f) / r^2). Series below r = 1e-4, exact rho above."""
    if yy < 1e-8:
        return 1.0 - yy, 1.0 - yy / 3.0, -2.0 / 3.0
    r = np.sqrt(yy)
    # One transcendental instead of tanh and cosh: with m = expm1(-2r) (accurate for small r),
    # tanh(r) = -m / (2 + m) and 1 / cosh(r)^2 = 4 (1 + m) / (2 + m)^2.
    m = np.expm1(-2.0 * r)
    inv = 1.0 / (2.0 + m)
    f = -m * inv / r
    rho = 4.0 * (1.0 + m) * inv * inv
    return rho, f, (rho - f) / yy


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _s_residual(y0, y1, y2, qx, qy, qz, inv_d, t):
    """Fill t (ray lengths) for y; return G (3), |G| and sum_i t_i^2 / d_i."""
    n = qx.shape[0]
    rho, f, cc = _ball_map(y0 * y0 + y1 * y1 + y2 * y2)
    z0, z1, z2 = y0 * f, y1 * f, y2 * f
    g0 = 0.0
    g1 = 0.0
    g2 = 0.0
    sw = 0.0
    for i in range(n):
        s = qx[i] * z0 + qy[i] * z1 + qz[i] * z2
        r = np.sqrt(s * s + rho)
        # For s < 0 the plain sum s + r cancels catastrophically; rho / (r - s) is the same number.
        ti = s + r if s >= 0.0 else rho / (r - s)
        t[i] = ti
        b = ti * ti
        g0 += b * qx[i]
        g1 += b * qy[i]
        g2 += b * qz[i]
        sw += b * inv_d[i]
    return g0, g1, g2, np.sqrt(g0 * g0 + g1 * g1 + g2 * g2), sw


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _s_eval(y0, y1, y2, qx, qy, qz, inv_d, t, k):
    """One fused pass: like _s_residual, and also the Jacobian dG/dy into k (9, row-major).

    dt_i/dz = (t_i q_i - z) / R_i, so J_z = 2 sum (t_i / R_i) q_i (t_i q_i - z)^T
    = 2 (A - b z^T); chained with dz/dy = a (I - z z^T).
    """
    n = qx.shape[0]
    rho, f, cc = _ball_map(y0 * y0 + y1 * y1 + y2 * y2)
    z0, z1, z2 = y0 * f, y1 * f, y2 * f
    g0 = g1 = g2 = sw = 0.0
    a00 = a01 = a02 = a11 = a12 = a22 = 0.0
    b0 = b1 = b2 = 0.0
    for i in range(n):
        x, yq, zq = qx[i], qy[i], qz[i]
        s = x * z0 + yq * z1 + zq * z2
        r = np.sqrt(s * s + rho)
        # u = r + |s|; t = u (s >= 0) or rho / u (s < 0, without the cancellation of s + r),
        # and c = t / r: both quotients from the one reciprocal 1 / (u r), so one division.
        u = r + abs(s)
        h = 1.0 / (u * r)
        ti = u if s >= 0.0 else rho * r * h
        t[i] = ti
        bt = ti * ti
        g0 += bt * x
        g1 += bt * yq
        g2 += bt * zq
        sw += bt * inv_d[i]
        c = ti * u * h
        ct = c * ti
        a00 += ct * x * x
        a01 += ct * x * yq
        a02 += ct * x * zq
        a11 += ct * yq * yq
        a12 += ct * yq * zq
        a22 += ct * zq * zq
        b0 += c * x
        b1 += c * yq
        b2 += c * zq
    j00 = 2.0 * (a00 - b0 * z0)
    j01 = 2.0 * (a01 - b0 * z1)
    j02 = 2.0 * (a02 - b0 * z2)
    j10 = 2.0 * (a01 - b1 * z0)
    j11 = 2.0 * (a11 - b1 * z1)
    j12 = 2.0 * (a12 - b1 * z2)
    j20 = 2.0 * (a02 - b2 * z0)
    j21 = 2.0 * (a12 - b2 * z1)
    j22 = 2.0 * (a22 - b2 * z2)
    # dz/dy = f I + cc y y^T
    jy0 = cc * (j00 * y0 + j01 * y1 + j02 * y2)
    jy1 = cc * (j10 * y0 + j11 * y1 + j12 * y2)
    jy2 = cc * (j20 * y0 + j21 * y1 + j22 * y2)
    k[0] = f * j00 + jy0 * y0
    k[1] = f * j01 + jy0 * y1
    k[2] = f * j02 + jy0 * y2
    k[3] = f * j10 + jy1 * y0
    k[4] = f * j11 + jy1 * y1
    k[5] = f * j12 + jy1 * y2
    k[6] = f * j20 + jy2 * y0
    k[7] = f * j21 + jy2 * y1
    k[8] = f * j22 + jy2 * y2
    return g0, g1, g2, np.sqrt(g0 * g0 + g1 * g1 + g2 * g2), sw


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _s_residual_sens(y0, y1, y2, qx, qy, qz, inv_d, t, sens):
    """Like _s_residual, and also dG/dp at fixed y into sens[:9] (row-major), so the next
    point along the curve can start from a first-order prediction rather than from this
    point's solution. With P_i = (I - q_i q_i^T) / d_i = -dq_i/dp and c_i = t_i / R_i:
    dG/dp = -2 (sum c_i t_i q_i / d_i) z^T + sum ((2 c_i t_i s_i + t_i^2) / d_i) q_i q_i^T
    - (sum t_i^2 / d_i) I.
    """
    n = qx.shape[0]
    rho, f, cc = _ball_map(y0 * y0 + y1 * y1 + y2 * y2)
    z0, z1, z2 = y0 * f, y1 * f, y2 * f
    g0 = g1 = g2 = sw = 0.0
    a0 = a1 = a2 = 0.0
    b00 = b01 = b02 = b11 = b12 = b22 = 0.0
    for i in range(n):
        x, yq, zq = qx[i], qy[i], qz[i]
        s = x * z0 + yq * z1 + zq * z2
        r = np.sqrt(s * s + rho)
        u = r + abs(s)
        h = 1.0 / (u * r)
        ti = u if s >= 0.0 else rho * r * h
        t[i] = ti
        bt = ti * ti
        g0 += bt * x
        g1 += bt * yq
        g2 += bt * zq
        di = inv_d[i]
        sw += bt * di
        e = ti * u * h * ti * di
        a0 += e * x
        a1 += e * yq
        a2 += e * zq
        wq = 2.0 * e * s + bt * di
        b00 += wq * x * x
        b01 += wq * x * yq
        b02 += wq * x * zq
        b11 += wq * yq * yq
        b12 += wq * yq * zq
        b22 += wq * zq * zq
    sens[0] = b00 - 2.0 * a0 * z0 - sw
    sens[1] = b01 - 2.0 * a0 * z1
    sens[2] = b02 - 2.0 * a0 * z2
    sens[3] = b01 - 2.0 * a1 * z0
    sens[4] = b11 - 2.0 * a1 * z1 - sw
    sens[5] = b12 - 2.0 * a1 * z2
    sens[6] = b02 - 2.0 * a2 * z0
    sens[7] = b12 - 2.0 * a2 * z1
    sens[8] = b22 - 2.0 * a2 * z2 - sw
    return g0, g1, g2, np.sqrt(g0 * g0 + g1 * g1 + g2 * g2), sw


@njit(cache=True, error_model="numpy", nogil=True)
def _s_newton(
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
    chord=False,
    sens=None,
    max_step=3.0,
):
    """Newton with backtracking in y from y (updated in place). Returns (converged, iterations).

    A full Newton step is evaluated with the fused pass, so an accepted full step already has
    the Jacobian for the next iteration: about one pass over the controls per iteration.
    ``kbuf`` is (2, 9) scratch: the current Jacobian and a trial one; on return ``kbuf[0]``
    holds the last Jacobian computed. With ``chord`` the first step uses that Jacobian as it
    is (it belongs to the neighbour whose solution ``y`` is), so the first pass needs only the
    residual; if that step does not descend, the exact Jacobian is computed and Newton goes on.
    With ``sens`` (10), a step predicted to be the last also leaves dG/dp in ``sens[:9]``, and
    ``sens[9]`` says (1.0) whether it did at the returned solution.
    """
    if sens is not None:
        sens[9] = 0.0
    y0, y1, y2 = y[0], y[1], y[2]
    cur = 0
    approx = chord
    if approx:
        g0, g1, g2, gn, sw = _s_residual(y0, y1, y2, qx, qy, qz, inv_d, t)
    else:
        g0, g1, g2, gn, sw = _s_eval(y0, y1, y2, qx, qy, qz, inv_d, t, kbuf[cur])
    have_jac = True
    t_at_y = True
    it = 0
    converged = False
    e_prev = 0.0
    while True:
        if gn <= tol * sw:
            converged = True
            break
        if it >= max_iter:
            break
        it += 1
        if sens is not None:
            sens[9] = 0.0  # another step: only a last one that is accepted leaves dG/dp
        if not have_jac:
            g0, g1, g2, gn, sw = _s_eval(y0, y1, y2, qx, qy, qz, inv_d, t, kbuf[cur])
            have_jac = True
            t_at_y = True
        k = kbuf[cur]
        d0, d1, d2, ok = _solve3(
            k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], -g0, -g1, -g2
        )
        accepted = False
        if ok:
            # A trust radius in y: |G| alone can keep falling while the iterate runs off to the
            # ball's edge in a wrong direction (seen on thin tetrahedra); a step of 3 already
            # changes rho by a factor e^6, so the radius costs nothing where the root is.
            dn = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            if dn > max_step:
                f = max_step / dn
                d0, d1, d2 = d0 * f, d1 * f, d2 * f
            n0, n1, n2 = y0 + d0, y1 + d1, y2 + d2
            # Quadratic convergence predicts the next error as e_k^3 / e_(k-1)^2; when that is
            # far below the tolerance the step will end the solve, so skip its Jacobian.
            e_k = gn / sw
            last = e_prev > 0.0 and e_k * e_k * e_k < 0.01 * tol * e_prev * e_prev
            e_prev = e_k
            if last and sens is not None:
                h0, h1, h2, hn, hw = _s_residual_sens(n0, n1, n2, qx, qy, qz, inv_d, t, sens)
            elif last:
                h0, h1, h2, hn, hw = _s_residual(n0, n1, n2, qx, qy, qz, inv_d, t)
            else:
                h0, h1, h2, hn, hw = _s_eval(n0, n1, n2, qx, qy, qz, inv_d, t, kbuf[1 - cur])
            t_at_y = False
            if hn < gn:
                y0, y1, y2, g0, g1, g2, gn, sw = n0, n1, n2, h0, h1, h2, hn, hw
                if last:
                    have_jac = False
                else:
                    cur = 1 - cur
                accepted = True
                approx = False
                t_at_y = True
                if last and sens is not None:
                    sens[9] = 1.0
            elif approx:
                accepted = False
            else:
                step = 0.5
                for _ in range(max_backtrack):
                    n0, n1, n2 = y0 + step * d0, y1 + step * d1, y2 + step * d2
                    h0, h1, h2, hn, hw = _s_residual(n0, n1, n2, qx, qy, qz, inv_d, t)
                    if hn < gn:
                        y0, y1, y2, g0, g1, g2, gn, sw = n0, n1, n2, h0, h1, h2, hn, hw
                        accepted = True
                        have_jac = False
                        t_at_y = True
                        break
                    step *= 0.5
        if not accepted and approx:
            # The neighbour's Jacobian gave no descent step: compute this point's and go on.
            approx = False
            have_jac = False
            it -= 1
            continue
        if not accepted:
            # Newton does not descend: a steepest-descent direction of |G|^2 / 2 (K^T G).
            e0 = -(k[0] * g0 + k[3] * g1 + k[6] * g2)
            e1 = -(k[1] * g0 + k[4] * g1 + k[7] * g2)
            e2 = -(k[2] * g0 + k[5] * g1 + k[8] * g2)
            en = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            if not en > 0.0:
                break
            step = max_step / en
            for _ in range(max_backtrack + 20):
                n0, n1, n2 = y0 + step * e0, y1 + step * e1, y2 + step * e2
                h0, h1, h2, hn, hw = _s_residual(n0, n1, n2, qx, qy, qz, inv_d, t)
                t_at_y = False
                if hn < gn:
                    y0, y1, y2, g0, g1, g2, gn, sw = n0, n1, n2, h0, h1, h2, hn, hw
                    accepted = True
                    have_jac = False
                    t_at_y = True
                    break
                step *= 0.5
            if not accepted:
                break
    if not t_at_y:
        _s_residual(y0, y1, y2, qx, qy, qz, inv_d, t)
    if cur == 1:
        for i in range(9):
            kbuf[0, i] = kbuf[1, i]
    y[0], y[1], y[2] = y0, y1, y2
    return converged, it


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _s_full(y0, y1, y2, qx, qy, qz, inv_d, t, c, ri, k, sens):
    """One pass that has it all: t, and per control c_i = t_i / R_i and 1 / R_i (for the
    first-order update of t in _s_lin); G, |G| and sum t_i^2 / d_i; the Jacobian dG/dy into
    k (9, row-major, as _s_eval) and dG/dp at fixed y into sens[:9] (as _s_residual_sens).
    Still one square root and one division per control: the rest are multiply-adds."""
    n = qx.shape[0]
    rho, f, cc = _ball_map(y0 * y0 + y1 * y1 + y2 * y2)
    z0, z1, z2 = y0 * f, y1 * f, y2 * f
    g0 = g1 = g2 = sw = 0.0
    a00 = a01 = a02 = a11 = a12 = a22 = 0.0
    b0 = b1 = b2 = 0.0
    p0 = p1 = p2 = 0.0
    e00 = e01 = e02 = e11 = e12 = e22 = 0.0
    for i in range(n):
        x, yq, zq = qx[i], qy[i], qz[i]
        s = x * z0 + yq * z1 + zq * z2
        r = np.sqrt(s * s + rho)
        u = r + abs(s)
        h = 1.0 / (u * r)
        ti = u if s >= 0.0 else rho * r * h
        rinv = u * h
        ci = ti * rinv
        t[i] = ti
        c[i] = ci
        ri[i] = rinv
        bt = ti * ti
        di = inv_d[i]
        g0 += bt * x
        g1 += bt * yq
        g2 += bt * zq
        sw += bt * di
        ct = ci * ti
        a00 += ct * x * x
        a01 += ct * x * yq
        a02 += ct * x * zq
        a11 += ct * yq * yq
        a12 += ct * yq * zq
        a22 += ct * zq * zq
        b0 += ci * x
        b1 += ci * yq
        b2 += ci * zq
        e = ct * di
        p0 += e * x
        p1 += e * yq
        p2 += e * zq
        wq = 2.0 * e * s + bt * di
        e00 += wq * x * x
        e01 += wq * x * yq
        e02 += wq * x * zq
        e11 += wq * yq * yq
        e12 += wq * yq * zq
        e22 += wq * zq * zq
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
    k[0] = f * j00 + jy0 * y0
    k[1] = f * j01 + jy0 * y1
    k[2] = f * j02 + jy0 * y2
    k[3] = f * j10 + jy1 * y0
    k[4] = f * j11 + jy1 * y1
    k[5] = f * j12 + jy1 * y2
    k[6] = f * j20 + jy2 * y0
    k[7] = f * j21 + jy2 * y1
    k[8] = f * j22 + jy2 * y2
    sens[0] = e00 - 2.0 * p0 * z0 - sw
    sens[1] = e01 - 2.0 * p0 * z1
    sens[2] = e02 - 2.0 * p0 * z2
    sens[3] = e01 - 2.0 * p1 * z0
    sens[4] = e11 - 2.0 * p1 * z1 - sw
    sens[5] = e12 - 2.0 * p1 * z2
    sens[6] = e02 - 2.0 * p2 * z0
    sens[7] = e12 - 2.0 * p2 * z1
    sens[8] = e22 - 2.0 * p2 * z2 - sw
    return g0, g1, g2, np.sqrt(g0 * g0 + g1 * g1 + g2 * g2), sw


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _s_lin(y0, y1, y2, d0, d1, d2, qx, qy, qz, inv_d, t, c, ri):
    """The last Newton step without a last pass: t at y + d to first order from the c and 1/R
    that _s_full left at y (dt_i = c_i q_i . dz - (z . dz) / R_i, dz = dz/dy d), in place;
    returns G, |G| and sum t_i^2 / d_i of those t. Their error is O(|d|^2), which the caller
    accepts only when this G meets the tolerance: G / sum(t_i^2 / d_i) is exactly the row's
    reproduction error, and the stored row is verified again from its own values."""
    n = qx.shape[0]
    rho, f, cc = _ball_map(y0 * y0 + y1 * y1 + y2 * y2)
    yd = cc * (y0 * d0 + y1 * d1 + y2 * d2)
    dz0 = f * d0 + yd * y0
    dz1 = f * d1 + yd * y1
    dz2 = f * d2 + yd * y2
    zdz = f * (y0 * dz0 + y1 * dz1 + y2 * dz2)
    g0 = g1 = g2 = sw = 0.0
    for i in range(n):
        x, yq, zq = qx[i], qy[i], qz[i]
        ti = t[i] + c[i] * (x * dz0 + yq * dz1 + zq * dz2) - zdz * ri[i]
        t[i] = ti
        bt = ti * ti
        g0 += bt * x
        g1 += bt * yq
        g2 += bt * zq
        sw += bt * inv_d[i]
    return g0, g1, g2, np.sqrt(g0 * g0 + g1 * g1 + g2 * g2), sw


@njit(cache=True, error_model="numpy", nogil=True)
def _s_fast(y, qx, qy, qz, inv_d, t, c, ri, kbuf, sens, tol, max_iter, chord, max_step=3.0):
    """The common case in few passes: plain Newton steps that descend, the first with the
    neighbour's Jacobian ``kbuf[0]`` when ``chord``, each later one with this point's own
    (from _s_full, which also leaves dG/dp in ``sens`` for the next point's prediction), and
    the last one taken to first order (_s_lin) when that already meets the tolerance.
    Returns (converged, iterations); not converged means "not the common case": ``y`` is
    left where it started and the caller runs the robust _s_newton from there. On success
    t holds the converged ray lengths at ``y`` and ``sens[9]`` says whether ``kbuf[0]`` and
    ``sens`` belong to this point."""
    y0, y1, y2 = y[0], y[1], y[2]
    k = kbuf[0]
    if chord:
        g0, g1, g2, gn, sw = _s_residual(y0, y1, y2, qx, qy, qz, inv_d, t)
        exact = False
    else:
        g0, g1, g2, gn, sw = _s_full(y0, y1, y2, qx, qy, qz, inv_d, t, c, ri, k, sens)
        exact = True
        sens[9] = 1.0
    it = 0
    while True:
        if gn <= tol * sw:
            y[0], y[1], y[2] = y0, y1, y2
            return True, it
        if it >= max_iter:
            return False, it
        it += 1
        d0, d1, d2, ok = _solve3(
            k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], -g0, -g1, -g2
        )
        if not ok:
            return False, it
        dn = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if dn > max_step:
            return False, it
        if exact and dn <= _LIN_STEP:
            h0, h1, h2, hn, hw = _s_lin(y0, y1, y2, d0, d1, d2, qx, qy, qz, inv_d, t, c, ri)
            if hn <= tol * hw:
                y[0], y[1], y[2] = y0 + d0, y1 + d1, y2 + d2
                return True, it
        n0, n1, n2 = y0 + d0, y1 + d1, y2 + d2
        h0, h1, h2, hn, hw = _s_full(n0, n1, n2, qx, qy, qz, inv_d, t, c, ri, k, sens)
        sens[9] = 1.0
        if not hn < gn:
            sens[9] = 0.0
            return False, it
        y0, y1, y2, g0, g1, g2, gn, sw = n0, n1, n2, h0, h1, h2, hn, hw
        exact = True


@njit(cache=True, error_model="numpy", nogil=True, inline="always")
def _moments(qx, qy, qz):
    """S = sum_i q_i and the 6 entries of M = sum_i q_i q_i^T (m00, m01, m02, m11, m12, m22):
    the linearization both schemes start from."""
    s0 = s1 = s2 = 0.0
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    for i in range(qx.shape[0]):
        s0 += qx[i]
        s1 += qy[i]
        s2 += qz[i]
        m00 += qx[i] * qx[i]
        m01 += qx[i] * qy[i]
        m02 += qx[i] * qz[i]
        m11 += qy[i] * qy[i]
        m12 += qy[i] * qz[i]
        m22 += qz[i] * qz[i]
    return s0, s1, s2, m00, m01, m02, m11, m12, m22


@njit(cache=True, error_model="numpy", nogil=True)
def _cold_start(qx, qy, qz, y):
    """Linearization of G at z = 0: G ~ S + 2 M z, so z0 = -M^-1 S / 2, shrunk to |z0| <= 0.9."""
    s0, s1, s2, m00, m01, m02, m11, m12, m22 = _moments(qx, qy, qz)
    z0, z1, z2, ok = _solve3(
        m00, m01, m02, m01, m11, m12, m02, m12, m22, -0.5 * s0, -0.5 * s1, -0.5 * s2
    )
    if not ok:
        z0 = z1 = z2 = 0.0
    zn = np.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
    if zn > 0.9:
        f = 0.9 / zn
        z0 *= f
        z1 *= f
        z2 *= f
        zn = 0.9
    inv = np.arctanh(zn) / zn if zn > 1e-12 else 1.0
    y[0], y[1], y[2] = z0 * inv, z1 * inv, z2 * inv


@njit(cache=True, error_model="numpy", nogil=True)
def _s_continuation(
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
):
    """Fallback for a point whose direct solve failed: follow the solution along the segment
    from ``c`` (a well-centred interior point) to ``p``. The hull is convex, so every point of
    the segment is inside, and each step is a short warm-started Newton solve; the step length
    adapts (halved on failure, grown on success). Leaves q, 1/d and t of ``p`` in the buffers.
    Returns (converged, iterations).
    """
    total = 0
    _directions(cx, cy, cz, vt, mask, coincident, qx, qy, qz, inv_d)
    _cold_start(qx, qy, qz, y)
    ok, used = _s_newton(y, qx, qy, qz, inv_d, t, kbuf, tol, max_iter, max_backtrack)
    total += used
    if not ok:
        return False, total
    tau = 0.0
    h = 0.25
    yb0, yb1, yb2 = y[0], y[1], y[2]
    steps = 0
    while tau < 1.0 and steps < 400:
        steps += 1
        nt = min(1.0, tau + h)
        _directions(
            cx + nt * (px - cx),
            cy + nt * (py - cy),
            cz + nt * (pz - cz),
            vt,
            mask,
            coincident,
            qx,
            qy,
            qz,
            inv_d,
        )
        y[0], y[1], y[2] = yb0, yb1, yb2
        # Intermediate points need only a rough solution to seed the next; p needs the tolerance.
        ok, used = _s_newton(
            y,
            qx,
            qy,
            qz,
            inv_d,
            t,
            kbuf,
            tol if nt == 1.0 else 1e3 * tol,
            12 if nt < 1.0 else max_iter,
            max_backtrack,
        )
        total += used
        if ok:
            tau = nt
            yb0, yb1, yb2 = y[0], y[1], y[2]
            h = min(1.0, 1.5 * h)
        else:
            h *= 0.5
            if h < 1e-6:
                break
    if tau < 1.0:
        _directions(px, py, pz, vt, mask, coincident, qx, qy, qz, inv_d)
        _s_residual(y[0], y[1], y[2], qx, qy, qz, inv_d, t)
        return False, total
    return True, total


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _directions(px, py, pz, vt, mask, coincident, qx, qy, qz, inv_d):
    """Unit directions to the controls and 1/d; returns the index of a coincident control or -1.

    ``vt`` (3, m) holds the controls' coordinates as rows (contiguous per axis, so the loop
    vectorizes: reading an (n, 3) array by column kept it scalar), ``mask`` (m,) is 1 for a
    real control and 0 for padding, whose direction and 1/d become exactly 0 (the sums over
    controls then ignore it, and the loop count is a multiple of the vector width).
    """
    n = vt.shape[1]
    near = 0.0
    for i in range(n):
        dx = vt[0, i] - px
        dy = vt[1, i] - py
        dz = vt[2, i] - pz
        d = np.sqrt(dx * dx + dy * dy + dz * dz)
        inv = mask[i] / d
        qx[i] = dx * inv
        qy[i] = dy * inv
        qz[i] = dz * inv
        inv_d[i] = inv
        # A count, not an index: tracking the index here kept LLVM from vectorizing the
        # square roots and divisions. d = 0 gives inv_d = inf, which counts.
        near += 0.0 if inv * coincident < 1.0 else 1.0
    if near == 0.0:
        return -1
    hit = 0
    best = inv_d[0]
    for i in range(1, n):
        if inv_d[i] > best:
            best = inv_d[i]
            hit = i
    return hit


@njit(cache=True, error_model="numpy", nogil=True)
def _soa_controls(controls, pad):
    """The controls as (3, m) rows and a (m,) mask, m = n rounded up to a multiple of ``pad``.

    Padding sits far outside the controls' bounding box (never coincident with a point); its
    mask is 0, so its direction and 1/d are exactly 0 and it adds nothing to any sum.
    """
    n = controls.shape[0]
    m = (n + pad - 1) // pad * pad
    vt = np.empty((3, m))
    mask = np.zeros(m)
    lo = np.inf
    hi = -np.inf
    for i in range(n):
        for a in range(3):
            vt[a, i] = controls[i, a]
            lo = min(lo, controls[i, a])
            hi = max(hi, controls[i, a])
        mask[i] = 1.0
    far = hi + 10.0 * (hi - lo) + 1.0
    for i in range(n, m):
        vt[0, i] = far
        vt[1, i] = far
        vt[2, i] = far
    return vt, mask


#: Points per block of prepare's containment test (their coordinates stay in L1).
_PREPARE_BLOCK = 256

_MORTON_BITS = 6  # per axis: 2^18 cells; points sharing a cell are close enough to warm-start


@njit(cache=True, error_model="numpy", nogil=True)
def _spread(x):
    """Spread the low _MORTON_BITS bits of x to every third bit."""
    r = 0
    for b in range(_MORTON_BITS):
        r |= ((x >> b) & 1) << (3 * b)
    return r


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def prepare(points, facets, hull_tol):
    """Containment test against the controls' hull facets and a space-filling-curve order.

    ``facets`` (F, 4) holds unit outward normals and offsets (n . x + d <= 0 inside). Returns
    ``outside`` (M,) bool (on or outside the hull) and ``order`` (M,) intp: the points sorted
    by Morton cell (a counting sort: O(M), points sharing a cell stay in file order).
    """
    m = points.shape[0]
    nf = facets.shape[0]
    lo0 = lo1 = lo2 = np.inf
    hi = -np.inf
    for k in range(m):
        lo0 = min(lo0, points[k, 0])
        lo1 = min(lo1, points[k, 1])
        lo2 = min(lo2, points[k, 2])
    for k in range(m):
        hi = max(hi, points[k, 0] - lo0, points[k, 1] - lo1, points[k, 2] - lo2)
    cells = 1 << _MORTON_BITS
    scale = (cells - 1) / hi if hi > 0 else 0.0
    outside = np.empty(m, dtype=np.bool_)
    code = np.empty(m, dtype=np.int64)
    # Blocks of points against every facet, the points innermost: one point's maximum over
    # the facets is a chain of dependent max() steps that does not vectorize (3.5 ms of a
    # 38 ms solve at 100k points x 50 facets); across points the steps are independent.
    nblocks = (m + _PREPARE_BLOCK - 1) // _PREPARE_BLOCK
    for blk in prange(nblocks):
        k0 = blk * _PREPARE_BLOCK
        k1 = min(m, k0 + _PREPARE_BLOCK)
        nb = k1 - k0
        x = np.empty(nb)
        y = np.empty(nb)
        z = np.empty(nb)
        worst = np.full(nb, -np.inf)
        for j in range(nb):
            x[j] = points[k0 + j, 0]
            y[j] = points[k0 + j, 1]
            z[j] = points[k0 + j, 2]
        for f in range(nf):
            a, b, c, d = facets[f, 0], facets[f, 1], facets[f, 2], facets[f, 3]
            for j in range(nb):
                v = a * x[j] + b * y[j] + c * z[j] + d
                worst[j] = v if v > worst[j] else worst[j]
        for j in range(nb):
            k = k0 + j
            outside[k] = not (worst[j] < -hull_tol)
            c0 = int((x[j] - lo0) * scale)
            c1 = int((y[j] - lo1) * scale)
            c2 = int((z[j] - lo2) * scale)
            code[k] = _spread(c0) | (_spread(c1) << 1) | (_spread(c2) << 2)
    ncode = 1 << (3 * _MORTON_BITS)
    count = np.zeros(ncode + 1, dtype=np.int64)
    for k in range(m):
        count[code[k] + 1] += 1
    for c in range(ncode):
        count[c + 1] += count[c]
    order = np.empty(m, dtype=np.intp)
    for k in range(m):
        order[count[code[k]]] = k
        count[code[k]] += 1
    return outside, order


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def gather_rows(points, order):
    """points[order] for an (M, 3) array, in parallel (numpy's fancy indexing is one thread:
    1.6 ms of a 0.05 s solve at 100k points)."""
    m = order.shape[0]
    out = np.empty((m, 3))
    for j in prange(m):
        k = order[j]
        out[j, 0] = points[k, 0]
        out[j, 1] = points[k, 1]
        out[j, 2] = points[k, 2]
    return out


@njit(cache=True, error_model="numpy", nogil=True, inline="always")
def _unit_row(k, hit, out, status, iters, err):
    """A point on control ``hit`` interpolates it: the unit row, exactly."""
    for i in range(out.shape[1]):
        out[k, i] = 0.0
    out[k, hit] = 1.0
    status[k] = 1
    iters[k] = 0
    err[k] = 0.0


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _store_s_row(k, t, inv_d, n, vt, px, py, pz, out, err):
    """_store_row for S-Celestial's w_i = t_i^2 / d_i, formed on the fly (no pass to fill w)."""
    sw = 0.0
    for i in range(n):
        sw += t[i] * t[i] * inv_d[i]
    inv = 1.0 / sw
    e0 = 0.0
    e1 = 0.0
    e2 = 0.0
    bad = 0.0
    for i in range(n):
        a = t[i] * t[i] * inv_d[i] * inv
        bad += 0.0 if a >= 0.0 else 1.0
        e0 += a * vt[0, i]
        e1 += a * vt[1, i]
        e2 += a * vt[2, i]
        out[k, i] = a
    e0 -= px
    e1 -= py
    e2 -= pz
    err[k] = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) if bad == 0.0 else np.nan


@njit(cache=True, error_model="numpy", nogil=True, fastmath=_FM)
def _store_row(k, w, n, vt, px, py, pz, out, err):
    """Normalize w into out[k] and record |sum_i alpha_i v_i - p|, computed from the row itself
    (NaN when a weight is negative or not a number). Branch-free, so it vectorizes."""
    sw = 0.0
    for i in range(n):
        sw += w[i]
    inv = 1.0 / sw
    e0 = 0.0
    e1 = 0.0
    e2 = 0.0
    bad = 0.0
    for i in range(n):
        a = w[i] * inv
        bad += 0.0 if a >= 0.0 else 1.0
        e0 += a * vt[0, i]
        e1 += a * vt[1, i]
        e2 += a * vt[2, i]
        out[k, i] = a
    e0 -= px
    e1 -= py
    e2 -= pz
    err[k] = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) if bad == 0.0 else np.nan


@njit(cache=True, error_model="numpy", nogil=True)
def _sensitivity(valid, k, sens, jn):
    """jn = dy/dp = -K^-1 (dG/dp) of a converged point (row-major 3x3), NaN when not valid."""
    ok = valid
    if ok:
        for col in range(3):
            x0, x1, x2, good = _solve3(
                k[0],
                k[1],
                k[2],
                k[3],
                k[4],
                k[5],
                k[6],
                k[7],
                k[8],
                -sens[col],
                -sens[3 + col],
                -sens[6 + col],
            )
            ok = ok and good
            jn[col], jn[3 + col], jn[6 + col] = x0, x1, x2
    if not ok:
        for i in range(9):
            jn[i] = np.nan


@njit(cache=True, error_model="numpy", nogil=True)
def _predict_change(y, dp0, dp1, dp2, jn, y_init, j_init, y_out, kp):
    """Incremental start of a point from its own old solution ``y`` (in place) plus the change
    that its neighbour at position ``kp`` (solved just before, into ``y_out[kp]``) saw, to
    first order in the step between them: y_old + (y_new - y_old)(kp) + (J_new - J_old)(kp) dp,
    with J = dy/dp. The change is a smooth field much smaller than y, so this is far closer
    than y_old alone (which misses the edit's whole effect) or the neighbour's first-order
    prediction (which misses y's curvature): on the 100k sphere, one control moved, median
    errors 7.7e-3, 2.8e-4 and 6.7e-6. Left as y_old when a term is missing (NaN)."""
    e0 = y_out[kp, 0] - y_init[kp, 0]
    e1 = y_out[kp, 1] - y_init[kp, 1]
    e2 = y_out[kp, 2] - y_init[kp, 2]
    for r in range(3):
        dj0 = jn[3 * r] - j_init[kp, 3 * r]
        dj1 = jn[3 * r + 1] - j_init[kp, 3 * r + 1]
        dj2 = jn[3 * r + 2] - j_init[kp, 3 * r + 2]
        v = dj0 * dp0 + dj1 * dp1 + dj2 * dp2
        if r == 0:
            e0 += v
        elif r == 1:
            e1 += v
        else:
            e2 += v
    if (
        np.isfinite(e0)
        and np.isfinite(e1)
        and np.isfinite(e2)
        and e0 * e0 + e1 * e1 + e2 * e2 < 1.0
    ):
        y[0] += e0
        y[1] += e1
        y[2] += e2


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def s_celestial_rows(
    points,
    order,
    start,
    stop,
    controls,
    tol,
    coincident,
    block,
    warm,
    y_init,
    j_init,
    use_init,
    y_out,
    j_out,
    warm_max_iter,
    max_iter,
    max_backtrack,
    out,
    status,
    iters,
    err,
):
    """S-Celestial rows of the points at positions start:stop of ``order``: ``points[j]`` is
    the point ``order[j]`` (the caller gathers them in processing order, so they are read in
    sequence: read by point along the curve, each was a cache miss, a quarter of the time on
    a randomly ordered 100k sphere), and its row goes to ``out[order[j]]``.

    Points are processed in blocks of ``block`` consecutive entries of ``order``, in parallel
    across blocks; within a block each point starts from its predecessor's solution when
    ``warm`` (the caller orders points along a space-filling curve), with at most
    ``warm_max_iter`` iterations before a restart from the linearized start. With ``use_init``
    the point at ``order[j]`` starts instead from its own ``y_init[j]`` (its solution for a
    slightly different set of controls: the solution does not depend on the controls' order)
    corrected by the change its predecessor saw (_predict_change), capped and restarted
    alike. Every point's final ``y`` goes to ``y_out[j]`` and its dy/dp to ``j_out[j]`` when
    that has rows (NaN for a point on a control, which has none). The per-point state is
    indexed by position in ``order``, not by point: read and written in sequence, where by
    point it cost a cache miss per array and point (slower than the pass it saved). ``err``
    receives each row's reproduction error, recomputed from the normalized row.
    """
    n = controls.shape[0]
    m = stop - start
    nblocks = (m + block - 1) // block
    # The controls' centroid: the start of the continuation fallback (inside: the hull is convex).
    cx = cy = cz = 0.0
    for i in range(n):
        cx += controls[i, 0] / n
        cy += controls[i, 1] / n
        cz += controls[i, 2] / n
    # Padded to a multiple of the vector width: no scalar remainder in the sums over controls.
    vt, mask = _soa_controls(controls, _PAD)
    mp = vt.shape[1]
    for b in prange(nblocks):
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
        y_start = np.zeros(3)
        jn = np.full(9, np.nan)  # dy/dp of the previous point's solution (NaN: none)
        have_warm = False
        ppx = ppy = ppz = 0.0
        kp = -1
        for j in range(start + b * block, min(stop, start + (b + 1) * block)):
            k = order[j]
            if j + _PREFETCH_AHEAD < stop:
                ahead = order[j + _PREFETCH_AHEAD]
                for i in range(0, n, 8):  # 8 doubles per 64-byte line
                    _prefetch_write(out, ahead, i)
                _prefetch_write(out, ahead, n - 1)
            px, py, pz = points[j, 0], points[j, 1], points[j, 2]
            hit = _directions(px, py, pz, vt, mask, coincident, qx, qy, qz, inv_d)
            if hit >= 0:
                _unit_row(k, hit, out, status, iters, err)
                y_out[j, 0] = y_out[j, 1] = y_out[j, 2] = np.nan
                if j_out.shape[0]:
                    for i in range(9):
                        j_out[j, i] = np.nan
                continue
            ok = False
            used = 0
            if use_init:
                y[0], y[1], y[2] = y_init[j, 0], y_init[j, 1], y_init[j, 2]
                if np.isfinite(y[0]) and np.isfinite(y[1]) and np.isfinite(y[2]):
                    if have_warm:
                        _predict_change(
                            y, px - ppx, py - ppy, pz - ppz, jn, y_init, j_init, y_out, kp
                        )
                    ok, used = _s_fast(
                        y, qx, qy, qz, inv_d, t, c, ri, kbuf, sens, tol, warm_max_iter, False
                    )
                    if not ok:
                        y[0], y[1], y[2] = y_init[j, 0], y_init[j, 1], y_init[j, 2]
                        ok, more = _s_newton(
                            y, qx, qy, qz, inv_d, t, kbuf, tol, warm_max_iter, max_backtrack
                        )
                        used += more
            elif warm and have_warm:
                if sens[9] == 1.0:
                    # First-order prediction from the neighbour: dy = -K^-1 (dG/dp) dp, with
                    # the neighbour's Jacobian; capped like a Newton step.
                    dp0, dp1, dp2 = px - ppx, py - ppy, pz - ppz
                    v0 = sens[0] * dp0 + sens[1] * dp1 + sens[2] * dp2
                    v1 = sens[3] * dp0 + sens[4] * dp1 + sens[5] * dp2
                    v2 = sens[6] * dp0 + sens[7] * dp1 + sens[8] * dp2
                    kk = kbuf[0]
                    e0, e1, e2, okp = _solve3(
                        kk[0], kk[1], kk[2], kk[3], kk[4], kk[5], kk[6], kk[7], kk[8], -v0, -v1, -v2
                    )
                    en = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                    if okp and en < 1.0:
                        y[0] += e0
                        y[1] += e1
                        y[2] += e2
                y_start[0], y_start[1], y_start[2] = y[0], y[1], y[2]
                ok, used = _s_fast(
                    y, qx, qy, qz, inv_d, t, c, ri, kbuf, sens, tol, warm_max_iter, True
                )
                if not ok:
                    y[0], y[1], y[2] = y_start[0], y_start[1], y_start[2]
                    ok, more = _s_newton(
                        y, qx, qy, qz, inv_d, t, kbuf, tol, warm_max_iter, max_backtrack, True, sens
                    )
                    used += more
            if not ok:
                _cold_start(qx, qy, qz, y)
                ok, more = _s_fast(y, qx, qy, qz, inv_d, t, c, ri, kbuf, sens, tol, max_iter, False)
                used += more
                if not ok:
                    _cold_start(qx, qy, qz, y)
                    ok, more = _s_newton(
                        y, qx, qy, qz, inv_d, t, kbuf, tol, max_iter, max_backtrack, False, sens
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
            have_warm = ok
            ppx, ppy, ppz = px, py, pz
            kp = j
            y_out[j, 0], y_out[j, 1], y_out[j, 2] = y[0], y[1], y[2]
            _sensitivity(ok and sens[9] == 1.0, kbuf[0], sens, jn)
            if j_out.shape[0]:
                for i in range(9):
                    j_out[j, i] = jn[i]
            _store_s_row(k, t, inv_d, n, vt, px, py, pz, out, err)
            status[k] = 1 if ok else 0
            iters[k] = used


@njit(cache=True, error_model="numpy", nogil=True)
def _t_objective(p0, p1, p2, qx, qy, qz, r0, r1, r2, e):
    """f(psi) = sum exp(psi . q_i) - r . psi; fills e_i = exp(psi . q_i). Inf when it overflows."""
    n = qx.shape[0]
    f = -(r0 * p0 + r1 * p1 + r2 * p2)
    for i in range(n):
        u = p0 * qx[i] + p1 * qy[i] + p2 * qz[i]
        if u > 700.0:
            return np.inf
        e[i] = np.exp(u)
        f += e[i]
    return f


@njit(cache=True, error_model="numpy", nogil=True, parallel=True)
def t_celestial_rows(
    points,
    order,
    start,
    stop,
    controls,
    s,
    tol,
    coincident,
    block,
    max_iter,
    max_backtrack,
    out,
    status,
    iters,
    err,
):
    """T-Celestial rows (paper eq. 8-9): beta_i = s_i + exp(psi . q_i), sum beta_i q_i = 0.

    Solved as the convex problem it is: minimize sum exp(psi . q_i) - r . psi with
    r = -sum s_i q_i, by Newton (SPD Hessian) with Armijo backtracking.
    """
    n = controls.shape[0]
    # Scratch arrays per block of points, not per point: an allocation per point cost more
    # than the solve on 30 controls.
    nblocks = (stop - start + block - 1) // block
    vt, mask = _soa_controls(controls, 1)
    for b in prange(nblocks):
        qx = np.empty(n)
        qy = np.empty(n)
        qz = np.empty(n)
        inv_d = np.empty(n)
        e = np.empty(n)
        w = np.empty(n)
        for j in range(start + b * block, min(stop, start + (b + 1) * block)):
            k = order[j]
            px, py, pz = points[k, 0], points[k, 1], points[k, 2]
            hit = _directions(px, py, pz, vt, mask, coincident, qx, qy, qz, inv_d)
            if hit >= 0:
                _unit_row(k, hit, out, status, iters, err)
                continue
            r0 = r1 = r2 = 0.0
            for i in range(n):
                r0 -= s[i] * qx[i]
                r1 -= s[i] * qy[i]
                r2 -= s[i] * qz[i]
            c0, c1, c2, m00, m01, m02, m11, m12, m22 = _moments(qx, qy, qz)
            # Linearized start (paper 4.2): sum (1 + psi . q_i) q_i = r  =>  M psi = r - S.
            p0, p1, p2, ok = _solve3(
                m00, m01, m02, m01, m11, m12, m02, m12, m22, r0 - c0, r1 - c1, r2 - c2
            )
            if not ok:
                p0 = p1 = p2 = 0.0
            f = _t_objective(p0, p1, p2, qx, qy, qz, r0, r1, r2, e)
            if not np.isfinite(f):
                p0 = p1 = p2 = 0.0
                f = _t_objective(p0, p1, p2, qx, qy, qz, r0, r1, r2, e)
            converged = False
            it = 0
            while True:
                g0 = -r0
                g1 = -r1
                g2 = -r2
                sw = 0.0
                esum = 0.0
                h00 = h01 = h02 = h11 = h12 = h22 = 0.0
                for i in range(n):
                    ei = e[i]
                    esum += ei
                    g0 += ei * qx[i]
                    g1 += ei * qy[i]
                    g2 += ei * qz[i]
                    sw += (s[i] + ei) * inv_d[i]
                    h00 += ei * qx[i] * qx[i]
                    h01 += ei * qx[i] * qy[i]
                    h02 += ei * qx[i] * qz[i]
                    h11 += ei * qy[i] * qy[i]
                    h12 += ei * qy[i] * qz[i]
                    h22 += ei * qz[i] * qz[i]
                # sum beta_i q_i = grad f: |grad f| / sum(beta_i / d_i) is the reproduction error.
                gn = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
                if gn <= tol * sw:
                    converged = True
                    break
                if it >= max_iter:
                    break
                it += 1
                d0, d1, d2, ok = _solve3(h00, h01, h02, h01, h11, h12, h02, h12, h22, -g0, -g1, -g2)
                if not ok:
                    d0, d1, d2 = -g0, -g1, -g2
                slope = g0 * d0 + g1 * d1 + g2 * d2
                if not slope < 0.0:
                    d0, d1, d2 = -g0, -g1, -g2
                    slope = -(gn * gn)
                # Near the minimum the decrease of f is below its rounding error; allow for it so
                # Armijo does not reject the very steps that reach the tolerance.
                noise = 8e-16 * (abs(f) + abs(r0 * p0 + r1 * p1 + r2 * p2) + esum)
                step = 1.0
                accepted = False
                for _ in range(max_backtrack):
                    n0, n1, n2 = p0 + step * d0, p1 + step * d1, p2 + step * d2
                    fn = _t_objective(n0, n1, n2, qx, qy, qz, r0, r1, r2, e)
                    if fn <= f + 1e-4 * step * slope + noise:
                        p0, p1, p2, f = n0, n1, n2, fn
                        accepted = True
                        break
                    step *= 0.5
                if not accepted:
                    _t_objective(p0, p1, p2, qx, qy, qz, r0, r1, r2, e)
                    break
            for i in range(n):
                w[i] = (s[i] + e[i]) * inv_d[i]
            _store_row(k, w, n, vt, px, py, pz, out, err)
            status[k] = 1 if converged else 0
            iters[k] = it


def compile_all() -> None:
    """Compile (or load from the on-disk cache) every kernel with the types the API uses."""
    from medideform.core import _lanes  # imports this module: here, not at the top

    pts = np.array([[0.1, 0.2, 0.15], [0.2, 0.1, 0.1]])
    ctl = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    order = np.arange(2, dtype=np.intp)
    status = np.empty(2, dtype=np.int8)
    iters = np.empty(2, dtype=np.int32)
    err = np.empty(2)
    prepare(pts, np.array([[1.0, 0.0, 0.0, -1.0]]), 1e-12)
    gather_rows(pts, order)
    for dtype in (np.float64, np.float32):
        out = np.empty((2, 4), dtype=dtype)
        ys = np.zeros((2, 3))
        js = np.zeros((2, 9))
        s_celestial_rows(
            pts,
            order,
            0,
            2,
            ctl,
            1e-13,
            1e-12,
            64,
            True,
            ys,
            js,
            False,
            ys,
            js,
            12,
            200,
            40,
            out,
            status,
            iters,
            err,
        )
        t_celestial_rows(
            pts, order, 0, 2, ctl, np.zeros(4), 1e-13, 1e-12, 64, 200, 40, out, status, iters, err
        )
        _lanes.s_celestial_lanes(
            pts,
            order,
            0,
            2,
            ctl,
            1e-13,
            1e-12,
            64,
            ys,
            js,
            False,
            ys,
            js,
            8,
            4,
            12,
            200,
            40,
            out,
            status,
            iters,
            err,
        )
