"""The reference solver the issue compares against: plain per-point numba Newton in the paper's
c-form, on all cores, started from the linearization of the equations around c = 0 (the
paper's centre-of-mass start, its section 5.3, often cycles without converging) and with
backtracking that accepts only a step lowering the scale-free residual.

Kept out of the package on purpose: it is the yardstick, not a product path (it has no
containment test and no row verification of its own).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

LAM = 1.5


@njit(cache=True, inline="always")
def _residual(c0, c1, c2, qx, qy, qz, lam):
    cn = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    f0 = f1 = f2 = 0.0
    sm = 0.0
    for i in range(qx.shape[0]):
        s = qx[i] * c0 + qy[i] * c1 + qz[i] * c2
        mu = s + np.sqrt(s * s + lam * lam + 2.0 * lam * cn)
        b = mu * mu
        f0 += b * qx[i]
        f1 += b * qy[i]
        f2 += b * qz[i]
        sm += b
    return f0, f1, f2, np.sqrt(f0 * f0 + f1 * f1 + f2 * f2) / sm


@njit(cache=True)
def _inv3(a00, a01, a02, a10, a11, a12, a20, a21, a22, b0, b1, b2):
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if det == 0.0:
        return 0.0, 0.0, 0.0
    inv = 1.0 / det
    x0 = (b0 * c00 + b1 * (a02 * a21 - a01 * a22) + b2 * (a01 * a12 - a02 * a11)) * inv
    x1 = (b0 * c01 + b1 * (a00 * a22 - a02 * a20) + b2 * (a02 * a10 - a00 * a12)) * inv
    x2 = (b0 * c02 + b1 * (a01 * a20 - a00 * a21) + b2 * (a00 * a11 - a01 * a10)) * inv
    return x0, x1, x2


@njit(cache=True, parallel=True)
def cform_weights(points, controls, tol, max_iter, out, iters):
    n = controls.shape[0]
    lam = LAM
    for k in prange(points.shape[0]):
        qx = np.empty(n)
        qy = np.empty(n)
        qz = np.empty(n)
        d = np.empty(n)
        s0 = s1 = s2 = 0.0
        m00 = m01 = m02 = m11 = m12 = m22 = 0.0
        for i in range(n):
            dx = controls[i, 0] - points[k, 0]
            dy = controls[i, 1] - points[k, 1]
            dz = controls[i, 2] - points[k, 2]
            di = np.sqrt(dx * dx + dy * dy + dz * dz)
            d[i] = di
            qx[i], qy[i], qz[i] = dx / di, dy / di, dz / di
            s0 += qx[i]
            s1 += qy[i]
            s2 += qz[i]
            m00 += qx[i] * qx[i]
            m01 += qx[i] * qy[i]
            m02 += qx[i] * qz[i]
            m11 += qy[i] * qy[i]
            m12 += qy[i] * qz[i]
            m22 += qz[i] * qz[i]
        w0, w1, w2 = _inv3(m00, m01, m02, m01, m11, m12, m02, m12, m22, s0, s1, s2)
        wn = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        u = min(wn, 0.95)
        f = -(lam / 2.0) / (1.0 - u)
        c0, c1, c2 = f * w0, f * w1, f * w2
        f0, f1, f2, res = _residual(c0, c1, c2, qx, qy, qz, lam)
        it = 0
        while res > tol and it < max_iter:
            it += 1
            cn = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            e0, e1, e2 = (c0 / cn, c1 / cn, c2 / cn) if cn > 0 else (0.0, 0.0, 0.0)
            j00 = j01 = j02 = j10 = j11 = j12 = j20 = j21 = j22 = 0.0
            for i in range(n):
                s = qx[i] * c0 + qy[i] * c1 + qz[i] * c2
                r = np.sqrt(s * s + lam * lam + 2.0 * lam * cn)
                mu = s + r
                g0 = qx[i] + (s * qx[i] + lam * e0) / r
                g1 = qy[i] + (s * qy[i] + lam * e1) / r
                g2 = qz[i] + (s * qz[i] + lam * e2) / r
                t = 2.0 * mu
                j00 += t * qx[i] * g0
                j01 += t * qx[i] * g1
                j02 += t * qx[i] * g2
                j10 += t * qy[i] * g0
                j11 += t * qy[i] * g1
                j12 += t * qy[i] * g2
                j20 += t * qz[i] * g0
                j21 += t * qz[i] * g1
                j22 += t * qz[i] * g2
            d0, d1, d2 = _inv3(j00, j01, j02, j10, j11, j12, j20, j21, j22, -f0, -f1, -f2)
            step = 1.0
            for _ in range(30):
                n0, n1, n2 = c0 + step * d0, c1 + step * d1, c2 + step * d2
                h0, h1, h2, hres = _residual(n0, n1, n2, qx, qy, qz, lam)
                if hres < res:
                    c0, c1, c2, f0, f1, f2, res = n0, n1, n2, h0, h1, h2, hres
                    break
                step *= 0.5
            else:
                break
        cn = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        sw = 0.0
        for i in range(n):
            s = qx[i] * c0 + qy[i] * c1 + qz[i] * c2
            mu = s + np.sqrt(s * s + lam * lam + 2.0 * lam * cn)
            out[k, i] = mu * mu / d[i]
            sw += out[k, i]
        for i in range(n):
            out[k, i] /= sw
        iters[k] = it


def baseline_weights(points: np.ndarray, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, n) weights and per-point iteration counts of the plain c-form solver."""
    p = np.ascontiguousarray(points, dtype=np.float64)
    v = np.ascontiguousarray(controls, dtype=np.float64)
    out = np.empty((len(p), len(v)))
    iters = np.empty(len(p), dtype=np.int32)
    cform_weights(p, v, 1e-13, 100, out, iters)
    return out, iters
