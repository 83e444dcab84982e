"""The edge profile: the fraction of a pixel square on the inner side of an edge (box_cdf),
convolved with a Gaussian PSF of variance tau (blur_cdf), and from it the coverages of the
model's silhouette, top face [and wall split] on a set of pixels with their parameter
derivatives (edge_coverages, model_terms). Each compiled kernel sits beside the NumPy
formula it replaced (the tests compare them). No constant here is chosen on data.
"""
import math

import numpy as np
from numba import njit


TAU_EXACT = 1e-10             # tau = sigma^2 (px^2) below this: the unblurred profile
# NumPy has no erf. A cubic Hermite interpolant of math.erfc on a 1/256 grid, with the
# exact density as node slopes, is within 3.3e-13 of it everywhere (test_baseline_v3 checks);
# beyond +-9 the CDF is 0 or 1 to double precision.
_PHI_LIM, _PHI_STEP = 9.0, 1.0 / 256
_PHI_T = np.arange(-_PHI_LIM, _PHI_LIM + 0.5 * _PHI_STEP, _PHI_STEP)
_PHI_F = np.array([0.5 * math.erfc(-t / math.sqrt(2.0)) for t in _PHI_T])
_PHI_D = np.exp(-0.5 * _PHI_T ** 2) / math.sqrt(2.0 * math.pi) * _PHI_STEP   # slope per step
_PHI_C2 = 3.0 * np.diff(_PHI_F) - 2.0 * _PHI_D[:-1] - _PHI_D[1:]
_PHI_C3 = -2.0 * np.diff(_PHI_F) + _PHI_D[:-1] + _PHI_D[1:]
_PHI_XMAX = len(_PHI_T) - 1 - 1e-9
INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


def profile_table(nabs, pix_size):
    """Per edge, the constants of the pixel-square profile: the square's projection on the
    edge normal is the sum of two uniforms of widths A >= B (side * |n_u|, side * |n_v|).
    Columns: half support (A + B) / 2, B, B / 2, 1 / A, 1 / (A B)."""
    A = np.maximum(np.maximum(nabs[:, 0], nabs[:, 1]) * pix_size, 1e-9)
    B = np.maximum(np.minimum(nabs[:, 0], nabs[:, 1]) * pix_size, 1e-6 * pix_size)
    return np.stack([0.5 * (A + B), B, 0.5 * B, 1.0 / A, 1.0 / (A * B)], axis=1)


def box_cdf(z, tab):
    """Fraction of a pixel square on the inner side of an edge at signed distance -z from its
    centre, and the derivative of that fraction w.r.t. z: the CDF of the sum of two
    uniforms (quadratic - linear - quadratic), evaluated on the lower half and mirrored."""
    half, B, B2, invA, invAB = tab.T
    w = np.maximum(half - np.abs(z), 0.0)                     # distance into the support
    lo = w < B
    g = np.where(lo, 0.5 * w * w * invAB, (w - B2) * invA)
    dens = np.where(lo, w * invAB, invA)                       # w = 0 gives 0: outside
    return np.where(z <= 0, g, 1.0 - g), dens


def norm_cdf(t):
    """Standard normal CDF of an array (Hermite interpolation of a math.erfc table)."""
    x = (np.asarray(t, np.float64) + _PHI_LIM) * (1.0 / _PHI_STEP)
    np.clip(x, 0.0, _PHI_XMAX, out=x)
    k = x.astype(np.intp)
    s = x - k
    return (np.take(_PHI_F, k) + s * (np.take(_PHI_D, k) + s * (np.take(_PHI_C2, k)
                                                                 + s * np.take(_PHI_C3, k))))


# The blurred profile is the fit's innermost arithmetic (every blurred step, the blur and
# the shadow search): compiled (numba), one pass per pixel, instead of ~30 NumPy passes
# over (4, M) temporaries. The same formulas, in the same order, as norm_cdf and the NumPy
# expressions they replace (the tests compare them; they agree to ~1e-13).
@njit(cache=True, inline="always")
def _phi(q):
    x = (q + _PHI_LIM) * (1.0 / _PHI_STEP)
    x = min(max(x, 0.0), _PHI_XMAX)
    k = int(x)
    s = x - k
    return _PHI_F[k] + s * (_PHI_D[k] + s * (_PHI_C2[k] + s * _PHI_C3[k]))


@njit(cache=True, inline="always")
def _knot(t, tau, sig):
    """Q, Q' and Phi at one knot (see blur_cdf)."""
    q = t * (1.0 / sig)
    P = _phi(q)
    p = math.exp(-0.5 * q * q) * INV_SQRT_2PI
    return 0.5 * ((t * t + tau) * P + (t * sig) * p), t * P + sig * p, P


def blur_cdf(z, tab, tau, derivs=True):
    """The pixel-square profile convolved with a Gaussian PSF of variance tau (px^2): the
    covered fraction G at z (as box_cdf), dG/dz and dG/dtau. The square's projection on the
    edge normal has the trapezoid density f(z) = sum_i s_i (z - c_i)_+ / (A B) with knots
    c = (-half, -half + B, half - B, half) and signs (+, -, -, +); so G is the same sum of
    Q(t) = E[(t + sigma N)_+^2] / 2 = ((t^2 + tau) Phi(t / sigma) + t sigma phi(t / sigma)) / 2,
    dG/dz of Q'(t) = t Phi + sigma phi, and dG/dtau of Phi / 2 (the heat equation:
    dG/dtau = G'' / 2). At tau = 0 this is box_cdf exactly, and dG/dtau = f'(z) / 2."""
    half, B, _, _, invAB = tab.T
    if tau <= TAU_EXACT:
        G, dens = box_cdf(z, tab)
        if not derivs:
            return G, None, None
        w = half - np.abs(z)
        dtau = np.where((w > 0) & (w < B), np.where(z < 0, 0.5, -0.5) * invAB, 0.0)
        return G, dens, dtau
    # the (+, -, -, +) sums over the knots, compiled (_blur_cdf_nb)
    z = np.ascontiguousarray(z, np.float64)
    G = np.empty(len(z))
    dG, dT = (np.empty(len(z)), np.empty(len(z))) if derivs else (G, G)
    _blur_cdf_nb(z, np.ascontiguousarray(tab, np.float64), float(tau), derivs, G, dG, dT)
    return (G, dG, dT) if derivs else (G, None, None)


@njit(cache=True)
def _blur_cdf_nb(z, tab, tau, derivs, G, dG, dT):
    sig = math.sqrt(tau)
    for i in range(z.shape[0]):
        half, B, invAB = tab[i, 0], tab[i, 1], tab[i, 4]
        q0, r0, p0 = _knot(z[i] + half, tau, sig)
        q1, r1, p1 = _knot(z[i] + (half - B), tau, sig)
        q2, r2, p2 = _knot(z[i] - (half - B), tau, sig)
        q3, r3, p3 = _knot(z[i] - half, tau, sig)
        G[i] = invAB * ((q0 - q1) - (q2 - q3))
        if derivs:
            dG[i] = invAB * ((r0 - r1) - (r2 - r3))
            dT[i] = 0.5 * invAB * ((p0 - p1) - (p2 - p3))


@njit(cache=True, inline="always")
def _profile(z, half, B, invA, invAB, tau, sig):
    """blur_cdf for one pixel: (G, dG/dz, dG/dtau), the box profile at tau <= TAU_EXACT."""
    if tau <= TAU_EXACT:
        w0 = half - abs(z)
        w = max(w0, 0.0)
        if w < B:
            g, dens = 0.5 * w * w * invAB, w * invAB
        else:
            g, dens = (w - 0.5 * B) * invA, invA
        dtau = 0.0
        if w0 > 0 and w0 < B:
            dtau = (0.5 if z < 0 else -0.5) * invAB
        return (g if z <= 0 else 1.0 - g), dens, dtau
    q0, r0, p0 = _knot(z + half, tau, sig)
    q1, r1, p1 = _knot(z + (half - B), tau, sig)
    q2, r2, p2 = _knot(z - (half - B), tau, sig)
    q3, r3, p3 = _knot(z - half, tau, sig)
    return (invAB * ((q0 - q1) - (q2 - q3)), invAB * ((r0 - r1) - (r2 - r3)),
            0.5 * invAB * ((p0 - p1) - (p2 - p3)))


@njit(cache=True)
def _edge_cov_nb(D, groups, glen, tab, tau, derivs, tau_col, cov, dcov):
    """model_terms' and Shadow.coverage's work in one pass per pixel, from the signed
    distances and their parameter derivatives D (E, 1 + P, N): for each coverage c the
    edge of largest distance among groups[c, :glen[c]] (the first of equal ones, as
    np.argmax), its blurred profile (tab: profile_table per edge), the coverage cov[c]
    and, when derivs, dcov[:, c] = -dG/dz times the distance's derivatives, with dG/dtau
    in column tau_col (none when < 0)."""
    sig = math.sqrt(tau)
    P = D.shape[1] - 1
    for i in range(D.shape[2]):
        e_prev = -1
        G, dens, dtau = 0.0, 0.0, 0.0
        for c in range(groups.shape[0]):
            e = groups[c, 0]
            best = D[e, 0, i]
            for j in range(1, glen[c]):
                f = groups[c, j]
                if D[f, 0, i] > best:
                    best, e = D[f, 0, i], f
            # S and T often share the deciding edge (a top edge on the silhouette): the
            # same profile, computed once
            if e != e_prev:
                G, dens, dtau = _profile(-best, tab[e, 0], tab[e, 1], tab[e, 3], tab[e, 4],
                                         tau, sig)
                e_prev = e
            cov[c, i] = G
            if derivs:
                for j in range(P):
                    col = j if (tau_col < 0 or j < tau_col) else j + 1
                    dcov[i, c, col] = -dens * D[e, 1 + j, i]
                if tau_col >= 0:
                    dcov[i, c, tau_col] = dtau


def edge_coverages(K, groups, tab, pix_t, tau, derivs, d_tau, extra=0):
    """_edge_cov_nb's caller: coverages (k, N) and derivatives (N, k, P [+1 for tau at
    column 3] [+ extra zero columns]) or None. The distances are one matrix product, as
    before the kernel existed, so the coverages are those of the NumPy code to the last
    bits (a model-drawn test image rounds the same)."""
    k, n = len(groups), pix_t.shape[1]
    D = (K.reshape(-1, 3) @ pix_t).reshape(K.shape[0], K.shape[1], n)
    g = np.zeros((k, max(len(x) for x in groups)), np.int64)
    for c, x in enumerate(groups):
        g[c, :len(x)] = x
    cov = np.empty((k, n))
    ncol = K.shape[1] - 1 + bool(d_tau) + extra
    dcov = np.zeros((n, k, ncol) if derivs else (1, 1, 1))
    _edge_cov_nb(D, g, np.array([len(x) for x in groups], np.int64), np.ascontiguousarray(tab),
                 float(tau), derivs, 3 if d_tau else -1, cov, dcov)
    return cov, (dcov if derivs else None)


def model_terms(lines, pix_t, pix_size, tau=0.0, d_tau=False, derivs=True):
    """Coverages (k, N) of S, T [and the split's negative side] on pixels pix_t (3, N) and
    their derivatives (N, k, 3) w.r.t. the pose -- (N, k, 4) with d/dtau last when d_tau --
    for a pixel of side pix_size blurred by a Gaussian of variance tau (px^2)."""
    groups = [lines.s_cols, np.arange(4)] + ([[lines.split]] if lines.split is not None else [])
    return edge_coverages(lines.K, groups, profile_table(lines.nabs, pix_size), pix_t, tau,
                          derivs, d_tau)
