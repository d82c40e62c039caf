"""Small dense linear algebra for the filters, hand-written for n = 6 and allocation-free.

* ``chol_kernel``: lower Cholesky factor; returns False (never raises) on a non-positive or non-finite
  pivot, which is the filters' positive-definiteness check.
* ``jacobi_eig_kernel``: cyclic Jacobi eigen-decomposition of a symmetric matrix (no LAPACK, so no
  exception on bad input; always terminates).
* ``repair_covariance_kernel``: the covariance recovery rule shared by the EKF and the UKF (below).

Recovery rule (``repair_covariance_kernel``). A covariance that fails the Cholesky check is replaced by
the nearest matrix, in the correlation metric, whose correlation eigenvalues are at least
``CORR_EIG_FLOOR``:

1. symmetrise, ``P <- (P + P^T) / 2``;
2. standard deviations ``d_i = sqrt(P_ii)``; a diagonal entry that is non-finite or <= 0 is replaced by
   the process-noise variance ``Q_ii`` (and its correlations by 0), a non-finite off-diagonal entry by 0;
3. correlation ``C = D^-1 P D^-1`` (entries clipped to [-1, 1]), ``C = V diag(lambda) V^T`` by Jacobi,
   ``lambda_i <- max(lambda_i, CORR_EIG_FLOOR)``, ``P <- D V diag(lambda) V^T D``;
4. if the result still fails the Cholesky check (it should not), ``P <- diag(d_i^2)``.

Working in correlation coordinates keeps the rule scale-free: the paper's states have variances from
1e-17 Wb^2 (fluxes) to 1e-1 N^2 m^2 (load torque), so a floor on the eigenvalues of P itself would either
do nothing for the fluxes or swamp them. A matrix that is PD with correlation eigenvalues above the floor
is left unchanged (up to rounding), which a test checks.
"""

from __future__ import annotations

import math

import numba as nb

CORR_EIG_FLOOR = 1e-9
_JACOBI_SWEEPS = 60


@nb.njit(cache=True, inline="always")
def matmul_kernel(a, b, out, n):
    """``out = a @ b`` for (n, n) matrices, summed in index order (``out`` must alias neither input)."""
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += a[i, k] * b[k, j]
            out[i, j] = acc


@nb.njit(cache=True)
def chol_kernel(a, lo, n):
    """Lower Cholesky factor of the leading ``n x n`` block of ``a`` into ``lo``; False if not PD."""
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= lo[j, k] * lo[j, k]
        if not (s > 0.0) or not math.isfinite(s):
            return False
        d = math.sqrt(s)
        lo[j, j] = d
        for i in range(j + 1, n):
            t = a[i, j]
            for k in range(j):
                t -= lo[i, k] * lo[j, k]
            lo[i, j] = t / d
            lo[j, i] = 0.0
    return True


@nb.njit(cache=True)
def symmetrise_kernel(a, n):
    for i in range(n):
        for j in range(i + 1, n):
            s = 0.5 * (a[i, j] + a[j, i])
            a[i, j] = s
            a[j, i] = s


@nb.njit(cache=True)
def all_finite_kernel(a, n):
    for i in range(n):
        for j in range(n):
            if not math.isfinite(a[i, j]):
                return False
    return True


@nb.njit(cache=True)
def vec_finite_kernel(v, n):
    for i in range(n):
        if not math.isfinite(v[i]):
            return False
    return True


@nb.njit(cache=True)
def jacobi_eig_kernel(a, v, n):
    """Eigen-decompose the symmetric ``a`` (n x n, overwritten: eigenvalues on its diagonal) with the
    eigenvectors in the columns of ``v``. Cyclic Jacobi rotations, at most ``_JACOBI_SWEEPS`` sweeps."""
    for i in range(n):
        for j in range(n):
            v[i, j] = 0.0
        v[i, i] = 1.0
    for _ in range(_JACOBI_SWEEPS):
        off = 0.0
        dia = 0.0
        for p in range(n):
            dia += a[p, p] * a[p, p]
            for q in range(p + 1, n):
                off += a[p, q] * a[p, q]
        if off <= 1e-32 * dia or off == 0.0:
            return
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = a[p, q]
                if apq == 0.0:
                    continue
                theta = (a[q, q] - a[p, p]) / (2.0 * apq)
                if abs(theta) > 1e150:
                    t = 0.5 / theta
                else:
                    t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                    if theta < 0.0:
                        t = -t
                c = 1.0 / math.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):
                    akp = a[k, p]
                    akq = a[k, q]
                    a[k, p] = c * akp - s * akq
                    a[k, q] = s * akp + c * akq
                for k in range(n):
                    apk = a[p, k]
                    aqk = a[q, k]
                    a[p, k] = c * apk - s * aqk
                    a[q, k] = s * apk + c * aqk
                for k in range(n):
                    vkp = v[k, p]
                    vkq = v[k, q]
                    v[k, p] = c * vkp - s * vkq
                    v[k, q] = s * vkp + c * vkq


@nb.njit(cache=True)
def repair_covariance_kernel(p, q, n, c, v, lo, d):
    """Apply the recovery rule of the module doc to ``p`` in place. ``c``, ``v``, ``lo`` are (n, n)
    scratch, ``d`` (n,) scratch."""
    symmetrise_kernel(p, n)
    for i in range(n):
        pii = p[i, i]
        if math.isfinite(pii) and pii > 0.0:
            d[i] = math.sqrt(pii)
        else:
            d[i] = math.sqrt(q[i, i]) if q[i, i] > 0.0 else 1e-150
            for j in range(n):
                p[i, j] = 0.0
                p[j, i] = 0.0
            p[i, i] = d[i] * d[i]
    for i in range(n):
        for j in range(n):
            if i == j:
                c[i, j] = 1.0
                continue
            r = p[i, j] / (d[i] * d[j])
            if not math.isfinite(r):
                r = 0.0
            elif r > 1.0:
                r = 1.0
            elif r < -1.0:
                r = -1.0
            c[i, j] = r
    jacobi_eig_kernel(c, v, n)
    for k in range(n):
        lam = c[k, k]
        if not (lam > CORR_EIG_FLOOR):
            lam = CORR_EIG_FLOOR
        c[k, k] = lam
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for k in range(n):
                s += v[i, k] * c[k, k] * v[j, k]
            s *= d[i] * d[j]
            p[i, j] = s
            p[j, i] = s
    if not chol_kernel(p, lo, n):
        for i in range(n):
            for j in range(n):
                p[i, j] = 0.0
            p[i, i] = d[i] * d[i]
