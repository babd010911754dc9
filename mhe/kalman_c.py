"""The forward Kalman and backward RTS recursions of :mod:`mhe.kalman` about a fixed
linearisation, in C (built once with the system compiler, cached by content hash, loaded with
ctypes).

The same equations as :func:`mhe.kalman._update` (the case where no measurement depends on the
held noise) and the RTS pass, on row-major dense matrices; in Python each stage costs tens of
small numpy calls, here one loop over the stages. :func:`available` says whether the library
could be built; callers fall back to the numpy recursion otherwise, and for any stage whose
measurements depend on the held noise.
"""
from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from models.compiled import cache_dir, compiler

log = logging.getLogger(__name__)

SOURCE = r"""
#include <math.h>
#include <string.h>

/* L L' = A (n x n, row-major, lower triangle written into L); 0 when positive definite */
static int chol(const double* a, double* l, int n) {
    for (int i = 0; i < n; ++i) {
        for (int j = 0; j <= i; ++j) {
            double s = a[i * n + j];
            for (int k = 0; k < j; ++k) s -= l[i * n + k] * l[j * n + k];
            if (i == j) {
                if (!(s > 0.0)) return 1;
                l[i * n + i] = sqrt(s);
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
        for (int j = i + 1; j < n; ++j) l[i * n + j] = 0.0;
    }
    return 0;
}

/* solve L L' X = B in place, B (n x m) row-major */
static void chol_solve(const double* l, double* b, int n, int m) {
    for (int i = 0; i < n; ++i) {
        double* bi = b + i * m;
        for (int k = 0; k < i; ++k) {
            double f = l[i * n + k];
            const double* bk = b + k * m;
            for (int j = 0; j < m; ++j) bi[j] -= f * bk[j];
        }
        double d = 1.0 / l[i * n + i];
        for (int j = 0; j < m; ++j) bi[j] *= d;
    }
    for (int i = n - 1; i >= 0; --i) {
        double* bi = b + i * m;
        for (int k = i + 1; k < n; ++k) {
            double f = l[k * n + i];
            const double* bk = b + k * m;
            for (int j = 0; j < m; ++j) bi[j] -= f * bk[j];
        }
        double d = 1.0 / l[i * n + i];
        for (int j = 0; j < m; ++j) bi[j] *= d;
    }
}

/* C (n x m) = A (n x k) B (k x m) */
static void mul_ab(const double* a, const double* b, double* c, int n, int k, int m) {
    memset(c, 0, sizeof(double) * n * m);
    for (int i = 0; i < n; ++i)
        for (int p = 0; p < k; ++p) {
            double f = a[i * k + p];
            if (f == 0.0) continue;
            const double* bp = b + p * m;
            double* ci = c + i * m;
            for (int j = 0; j < m; ++j) ci[j] += f * bp[j];
        }
}

/* C (n x m) = A (n x k) B' with B (m x k) */
static void mul_abt(const double* a, const double* b, double* c, int n, int k, int m) {
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < m; ++j) {
            double s = 0.0;
            const double* ai = a + i * k;
            const double* bj = b + j * k;
            for (int p = 0; p < k; ++p) s += ai[p] * bj[p];
            c[i * m + j] = s;
        }
}

static void symmetrise(double* p, int n) {
    for (int i = 0; i < n; ++i)
        for (int j = i + 1; j < n; ++j) {
            double v = 0.5 * (p[i * n + j] + p[j * n + i]);
            p[i * n + j] = v;
            p[j * n + i] = v;
        }
}

/* Forward pass over K stages. m (nx), p (nx x nx) in: the prior of the first node; out: the
   prediction of the node after the last stage. work: >= 4 nx^2 + nw nx + 3 ne nx + 2 ne^2
   + 2 nx + 2 ne.
   Returns 0, or 1 + the stage whose innovation covariance was not positive definite. */
int kalman_forward(int K, int nx, int nw, int ne,
                   const double* e, const double* jx, const double* ew, const double* xn,
                   const double* fx, const double* fw, const double* xlin, const double* wslin,
                   double* m, double* p, int cov_at, double* m_at, double* p_at,
                   double* x_filt, double* var_filt, double* nis, int* n_meas,
                   double* st_mpost, double* st_ppost, double* st_fp, double* st_mnext,
                   double* st_pnext, double* work) {
    double* h = work;                     /* ne x nx  active rows */
    double* hp = h + ne * nx;             /* ne x nx  H P */
    double* s = hp + ne * nx;             /* ne x ne */
    double* l = s + ne * ne;              /* ne x ne */
    double* x = l + ne * ne;              /* ne x (nx + 1) */
    double* innov = x + ne * (nx + 1);    /* ne */
    double* d = innov + ne;               /* nx */
    double* mpost = d + nx;               /* nx */
    double* ppost = mpost + nx;           /* nx x nx */
    double* fp = ppost + nx * nx;         /* nx x nx */
    double* ppost_t = fp + nx * nx;       /* nx x nx */
    double* gt = ppost_t + nx * nx;       /* nw x nx */
    for (int k = 0; k < K; ++k) {
        const double* ek = e + (size_t)k * ne;
        const double* jk = jx + (size_t)k * ne * nx;
        const double* wk = ew + (size_t)k * ne;
        const double* xl = xlin + (size_t)k * nx;
        int r = 0;
        for (int i = 0; i < ne; ++i) {
            int act = ek[i] != 0.0;
            for (int a = 0; a < nx && !act; ++a) act = jk[i * nx + a] != 0.0;
            if (!act) continue;
            memcpy(h + r * nx, jk + i * nx, sizeof(double) * nx);
            innov[r] = ek[i];
            s[r * ne] = 1.0 / wk[i];     /* R, kept in the first column for now */
            ++r;
        }
        for (int a = 0; a < nx; ++a) d[a] = m[a] - xl[a];
        memcpy(mpost, m, sizeof(double) * nx);
        memcpy(ppost, p, sizeof(double) * nx * nx);
        nis[k] = 0.0;
        n_meas[k] = r;
        if (r > 256) return 1 + k;
        if (r > 0) {
            double rdiag[256];
            for (int i = 0; i < r; ++i) {
                rdiag[i] = s[i * ne];
                double v = innov[i];
                for (int a = 0; a < nx; ++a) v += h[i * nx + a] * d[a];
                innov[i] = -v;                                   /* -(e0 + H (m - x0)) */
            }
            mul_abt(h, p, hp, r, nx, nx);                        /* H P */
            mul_abt(hp, h, s, r, nx, r);                         /* S = H P H' */
            for (int i = 0; i < r; ++i) s[i * r + i] += rdiag[i];
            if (chol(s, l, r)) return 1 + k;
            for (int i = 0; i < r; ++i) {
                memcpy(x + i * (nx + 1), hp + i * nx, sizeof(double) * nx);
                x[i * (nx + 1) + nx] = innov[i];
            }
            chol_solve(l, x, r, nx + 1);                         /* S^-1 [H P, innov] */
            double q = 0.0;
            for (int i = 0; i < r; ++i) {
                double g = x[i * (nx + 1) + nx];
                q += innov[i] * g;
                const double* hpi = hp + i * nx;
                for (int a = 0; a < nx; ++a) mpost[a] += hpi[a] * g;
            }
            nis[k] = q;
            for (int i = 0; i < r; ++i) {                        /* P - (HP)' S^-1 HP */
                const double* hpi = hp + i * nx;
                const double* xi = x + i * (nx + 1);
                for (int a = 0; a < nx; ++a) {
                    double f = hpi[a];
                    double* pa = ppost + a * nx;
                    for (int b = 0; b < nx; ++b) pa[b] -= f * xi[b];
                }
            }
            symmetrise(ppost, nx);
        }
        const double* fk = fx + (size_t)k * nx * nx;
        const double* gk = fw + (size_t)k * nx * nw;
        const double* wl = wslin + (size_t)k * nw;
        for (int a = 0; a < nx; ++a) d[a] = mpost[a] - xl[a];
        for (int a = 0; a < nx; ++a) {                           /* f0 + F dx - G ws0 */
            double v = xn[(size_t)k * nx + a];
            for (int b = 0; b < nx; ++b) v += fk[a * nx + b] * d[b];
            for (int b = 0; b < nw; ++b) v -= gk[a * nw + b] * wl[b];
            m[a] = v;
        }
        mul_ab(fk, ppost, fp, nx, nx, nx);                       /* F P+ (F is sparse) */
        for (int a = 0; a < nx; ++a)                             /* (F P+)' = P+ F' */
            for (int b = 0; b < nx; ++b) ppost_t[b * nx + a] = fp[a * nx + b];
        mul_ab(fk, ppost_t, p, nx, nx, nx);                      /* F P+ F' */
        for (int a = 0; a < nx; ++a)
            for (int c = 0; c < nw; ++c) gt[c * nx + a] = gk[a * nw + c];
        for (int a = 0; a < nx; ++a)                             /* + G G' (G is sparse) */
            for (int c = 0; c < nw; ++c) {
                double f = gk[a * nw + c];
                if (f == 0.0) continue;
                const double* gc = gt + c * nx;
                double* pa = p + a * nx;
                for (int b = 0; b < nx; ++b) pa[b] += f * gc[b];
            }
        symmetrise(p, nx);
        memcpy(x_filt + (size_t)k * nx, mpost, sizeof(double) * nx);
        for (int a = 0; a < nx; ++a) var_filt[(size_t)k * nx + a] = ppost[a * nx + a];
        if (st_mpost) {
            memcpy(st_mpost + (size_t)k * nx, mpost, sizeof(double) * nx);
            memcpy(st_ppost + (size_t)k * nx * nx, ppost, sizeof(double) * nx * nx);
            memcpy(st_fp + (size_t)k * nx * nx, fp, sizeof(double) * nx * nx);
            memcpy(st_mnext + (size_t)k * nx, m, sizeof(double) * nx);
            memcpy(st_pnext + (size_t)k * nx * nx, p, sizeof(double) * nx * nx);
        }
        if (cov_at == k + 1) {
            memcpy(m_at, m, sizeof(double) * nx);
            memcpy(p_at, p, sizeof(double) * nx * nx);
        }
    }
    return 0;
}

/* Backward (RTS) pass over K stages, from xs, ps (the smoothed last node) in; out: the first
   node's. The gain's rows are Sigma Phi' = [P+ F'; G'] (the held noise is independent of x_k
   a priori and no measurement depends on it), so the means need only P_{k+1}^-1 dx and the
   covariance C_x = (F P+)' P_{k+1}^-1 (skipped when with_cov is 0: the means only, what a
   Gauss-Newton iteration before the last needs). work: >= 4 nx^2 + 2 nx + nw.
   Returns 0, or 1 + the stage whose predicted covariance was not positive definite. */
int kalman_backward(int K, int nx, int nw, const double* fw,
                    const double* st_mpost, const double* st_ppost, const double* st_fp,
                    const double* st_mnext, const double* st_pnext,
                    double* xs, double* ps, double* x_s, double* var_s, double* ws_s,
                    int with_cov, double* work) {
    double* l = work;                 /* nx x nx */
    double* x = l + nx * nx;          /* nx x nx:  P+^-1 F P = C_x' */
    double* dmat = x + nx * nx;       /* nx x nx */
    double* t = dmat + nx * nx;       /* nx x nx */
    double* dx = t + nx * nx;         /* nx */
    double* zs = dx + nx;             /* nx + nw */
    for (int k = K - 1; k >= 0; --k) {
        const double* pn = st_pnext + (size_t)k * nx * nx;
        const double* fp = st_fp + (size_t)k * nx * nx;
        const double* gk = fw + (size_t)k * nx * nw;
        if (chol(pn, l, nx)) return 1 + k;
        for (int a = 0; a < nx; ++a) dx[a] = xs[a] - st_mnext[(size_t)k * nx + a];
        chol_solve(l, dx, nx, 1);                                /* P+^-1 (x^s - m) */
        for (int j = 0; j < nx; ++j) zs[j] = st_mpost[(size_t)k * nx + j];
        for (int c = 0; c < nw; ++c) zs[nx + c] = 0.0;
        for (int a = 0; a < nx; ++a) {
            double f = dx[a];
            const double* fpa = fp + a * nx;
            const double* ga = gk + a * nw;
            for (int j = 0; j < nx; ++j) zs[j] += fpa[j] * f;
            for (int c = 0; c < nw; ++c) zs[nx + c] += ga[c] * f;
        }
        memcpy(xs, zs, sizeof(double) * nx);
        memcpy(x_s + (size_t)k * nx, zs, sizeof(double) * nx);
        memcpy(ws_s + (size_t)k * nw, zs + nx, sizeof(double) * nw);
        if (!with_cov) continue;                                 /* the means only */
        memcpy(x, fp, sizeof(double) * nx * nx);
        chol_solve(l, x, nx, nx);                                /* P+^-1 F P = C_x' */
        for (int a = 0; a < nx * nx; ++a) dmat[a] = ps[a] - pn[a];
        memset(t, 0, sizeof(double) * nx * nx);                  /* T = C_x D */
        for (int a = 0; a < nx; ++a) {
            const double* xa = x + a * nx;
            const double* da = dmat + a * nx;
            for (int j = 0; j < nx; ++j) {
                double f = xa[j];
                double* tj = t + j * nx;
                for (int b = 0; b < nx; ++b) tj[b] += f * da[b];
            }
        }
        memcpy(ps, st_ppost + (size_t)k * nx * nx, sizeof(double) * nx * nx);
        for (int j = 0; j < nx; ++j) {                           /* + T C_x' */
            const double* tj = t + j * nx;
            double* pj = ps + j * nx;
            for (int b = 0; b < nx; ++b) {
                double f = tj[b];
                const double* xb = x + b * nx;
                for (int c = 0; c < nx; ++c) pj[c] += f * xb[c];
            }
        }
        symmetrise(ps, nx);
        for (int a = 0; a < nx; ++a) var_s[(size_t)k * nx + a] = ps[a * nx + a];
    }
    return 0;
}
"""

FLAGS = ("-O3", "-march=native", "-fPIC", "-shared")
_LIB = None
_TRIED = False


def library():
    """The loaded library (built on first use), or None when no compiler works."""
    global _LIB, _TRIED
    if _TRIED:
        return _LIB
    _TRIED = True
    try:
        key = hashlib.sha256((SOURCE + " ".join(FLAGS)).encode()).hexdigest()[:16]
        folder = cache_dir()
        path = folder / f"kalman_pass_{key}.so"
        if not path.exists():
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                src = Path(tmp) / "kalman_pass.c"
                src.write_text(SOURCE)
                built = Path(tmp) / path.name
                proc = subprocess.run([compiler(), *FLAGS, str(src), "-o", str(built), "-lm"],
                                      capture_output=True, text=True)
                if proc.returncode != 0:
                    raise RuntimeError(proc.stderr[-2000:])
                os.replace(built, path)
        lib = ctypes.CDLL(str(path))
        lib.kalman_forward.restype = ctypes.c_int
        lib.kalman_backward.restype = ctypes.c_int
        _LIB = lib
    except (RuntimeError, OSError) as err:
        log.warning("the C Kalman pass is unavailable (%s); using numpy", err)
        _LIB = None
    return _LIB


def available() -> bool:
    return library() is not None


def _ptr(a):
    return None if a is None else a.ctypes.data_as(ctypes.c_void_p)


def forward(lin, x_lin, ws_lin, m, p, cov_at, out, stores, k_off):
    """Forward pass over one block of stages (``lin`` a :class:`mhe.kalman.Linearisation`),
    continuing from ``m``, ``p`` (updated in place); results written into ``out`` and
    ``stores`` from stage ``k_off``. Returns the C status (0: ok)."""
    lib = library()
    k, ne, nx = lin.e.shape[0], lin.e.shape[1], lin.xn.shape[1]
    nw = lin.fw.shape[2]
    c = np.ascontiguousarray
    arrays = [c(lin.e), c(lin.jx), c(lin.ew), c(lin.xn), c(lin.fx), c(lin.fw), c(x_lin[:k]),
              c(ws_lin[:k])]
    m_at, p_at = out["m_at"], out["p_at"]
    work = np.empty(4 * nx * nx + nw * nx + 3 * ne * nx + 2 * ne * ne + 4 * nx + 3 * ne + 8)
    sl = slice(k_off, k_off + k)
    views = [out["x_filt"][sl], out["var_filt"][sl], out["nis"][sl], out["n_meas"][sl]]
    st = [None] * 5 if stores is None else [s[sl] for s in stores]
    return lib.kalman_forward(
        ctypes.c_int(k), ctypes.c_int(nx), ctypes.c_int(nw), ctypes.c_int(ne),
        *(_ptr(a) for a in arrays), _ptr(m), _ptr(p),
        ctypes.c_int(-1 if cov_at is None else cov_at - k_off), _ptr(m_at), _ptr(p_at),
        *(_ptr(v) for v in views), *(_ptr(s) for s in st), _ptr(work))


def backward(fw, stores, xs, ps, out, with_cov: bool = True):
    """Backward pass over all stages (``fw`` (K, nx, nw) contiguous, ``stores`` from
    :func:`forward`); ``xs``, ``ps`` the last node's smoothed mean and covariance; without
    ``with_cov`` the smoothed variances are not computed (left as they are in ``out``)."""
    lib = library()
    k, nx, nw = fw.shape
    work = np.empty(4 * nx * nx + 2 * nx + nw + 8)
    return lib.kalman_backward(ctypes.c_int(k), ctypes.c_int(nx), ctypes.c_int(nw), _ptr(fw),
                               *(_ptr(s) for s in stores), _ptr(xs), _ptr(ps),
                               _ptr(out["x_s"]), _ptr(out["var_s"]), _ptr(out["ws_s"]),
                               ctypes.c_int(1 if with_cov else 0), _ptr(work))
