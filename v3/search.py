"""The fit's two searches before its exact steps: the blur width to start from (blur_search: a
grid of widths, then a parabola) and whether the cube's shadow shows and from which offset
(shadow_search: trial offsets, kept only if they look like a shadow). The compiled grid and
trial fits sit beside the NumPy formulas they replaced. Its tuning constants were chosen on
train images (hard, easy and field train and corruptions of them; docs/v3.md, "What was
chosen on what"); the shadow criteria were checked on the shadow-free hard train images.
"""
import math

import numpy as np
from numba import njit

from v3.band import MIN_BAND, make_window
from v3.gauss_newton import (RIDGE, _dot, _residual_nb, _solve_nb, colour_design, noise_scale,
                             solve_colours)
from v3.profile import _edge_cov_nb, model_terms, profile_table
from v3.shadow import Shadow


SEARCH_SIGMA = 1.5                      # px, blur_search's band is chosen for this blur width
SHADOW_LENGTHS = (0.01, 0.025)          # m, the shadow search's offsets (8 directions each)
SHADOW_GAIN = 0.1                       # ... kept if it cuts the residual by this fraction,
SHADOW_MIN_AREA = 0.03                  # shades this fraction of the band and
SHADOW_MIN_DROP = 0.08                  # is darker than the table by this fraction of its luma


def blur_search(rgb, lines, grid_sse=None):
    """The blur variance tau to start the exact steps from: the plain least-squares residual
    of the band at the current pose for each blur width on SIGMA_GRID (one camera blur for
    all channels), refined by a parabola through the best grid point and its neighbours.
    A 1-D search first, because Gauss-Newton on tau from 0 is slow: the profile bends
    strongly in tau there (its derivative at tau = 0 lives on the box's ramps only).
    grid_sse: the function giving the grid's residuals (default blur_grid_sse, compiled;
    blur_grid_sse_numpy is the NumPy it replaced)."""
    win = make_window(rgb, lines, SEARCH_SIGMA)
    sel = win.band(lines, SEARCH_SIGMA)
    if len(sel) < MIN_BAND:
        return 0.0
    y, pix_t, grad = win.y[sel], win.pix_t[:, sel], win.grad[sel]
    sse = (grid_sse or blur_grid_sse)(lines, pix_t, grad, y)
    grid = np.asarray(lines.sigma_grid)
    j = int(np.argmin(sse))
    s = grid[j]
    if 0 < j < len(grid) - 1:                       # vertex of the parabola through 3 points
        y0, y1, y2 = sse[j - 1:j + 2]
        den = y0 - 2 * y1 + y2
        if den > 0:
            s = grid[j] + 0.5 * (grid[j + 1] - grid[j]) * (y0 - y2) / den
    return float(np.clip(s, 0.0, lines.sigma_max)) ** 2


def blur_grid_sse_numpy(lines, pix_t, grad, y):
    """blur_search's residual sums of squares (J,) on the pixels pix_t for each blur width
    of SIGMA_GRID: every grid point's design at once, one batched solve (solve_colours'
    arithmetic with unit weights). The NumPy formulas blur_grid_sse compiles."""
    A = np.stack([colour_design(model_terms(lines, pix_t, 1.0, s * s, derivs=False)[0], grad,
                                lines)[0] for s in lines.sigma_grid])       # (J, N, m)
    At = A.transpose(0, 2, 1)
    AtA = At @ A
    m = A.shape[2]
    AtA[:, np.arange(m), np.arange(m)] += RIDGE
    r = y[None] - A @ np.linalg.solve(AtA, At @ y)
    return np.einsum("jnc,jnc->j", r, r)


def blur_grid_sse(lines, pix_t, grad, y):
    """blur_grid_sse_numpy in one compiled pass (_blur_sse_nb): the distances once for all
    grid points (the pose is the same), per grid point the coverages (_edge_cov_nb), the
    design rows of colour_design, the ridged normal equations, their solve and the residual."""
    groups = [lines.s_cols, np.arange(4)] + ([[lines.split]] if lines.split is not None else [])
    g = np.zeros((len(groups), max(len(x) for x in groups)), np.int64)
    for c, x in enumerate(groups):
        g[c, :len(x)] = x
    n = pix_t.shape[1]
    D = (lines.K[:, 0, :] @ pix_t).reshape(len(lines.K), 1, n)
    nw = 2 if lines.split is not None else min(len(lines.walls), 1)
    sse = np.empty(len(lines.sigma_grid))
    ok = _blur_sse_nb(D, g, np.array([len(x) for x in groups], np.int64),
                      np.ascontiguousarray(profile_table(lines.nabs, 1.0)),
                      np.array([s * s for s in lines.sigma_grid]), np.ascontiguousarray(grad.T),
                      np.ascontiguousarray(y.T), nw, bool(getattr(lines, "split_first", False)),
                      sse)
    if not ok:
        raise np.linalg.LinAlgError("Singular matrix")
    return sse


@njit(cache=True)
def _blur_sse_nb(D, groups, glen, tab, taus, gradt, yt, nw, split_first, sse):
    n = D.shape[2]
    cov = np.empty((groups.shape[0], n))
    dcov = np.zeros((1, 1, 1))
    m = 6 + nw
    V = np.empty((m, n))
    rt = np.empty((3, n))
    for j in range(taus.shape[0]):
        _edge_cov_nb(D, groups, glen, tab, taus[j], False, -1, cov, dcov)
        for i in range(n):
            table = 1.0 - cov[0, i]
            for c in range(3):
                V[c, i] = gradt[c, i] * table
                V[3 + c, i] = gradt[c, i] * cov[1, i]
            cw = max(cov[0, i] - cov[1, i], 0.0)
            if nw == 2:
                share = cov[2, i] if split_first else 1.0 - cov[2, i]
                V[6, i] = cw * share
                V[7, i] = cw - V[6, i]
            elif nw == 1:
                V[6, i] = cw
        AtA = np.zeros((m, m))
        Aty = np.zeros((m, 3))
        for a in range(m):
            for b in range(a, m):
                AtA[a, b] = _dot(V[a], V[b])
            for c in range(3):
                Aty[a, c] = _dot(V[a], yt[c])
        for a in range(m):
            AtA[a, a] += RIDGE
            for b in range(a):
                AtA[a, b] = AtA[b, a]
        C, ok = _solve_nb(AtA, Aty)
        if not ok:
            return False
        _residual_nb(V, yt, C, rt)
        sse[j] = _dot(rt[0], rt[0]) + _dot(rt[1], rt[1]) + _dot(rt[2], rt[2])
    return True


def shadow_search(win, sel, cam, lines, pose, tau):
    """Whether the cube's shadow shows beside it, and from which offset d (m) to fit it:
    the plain least-squares fit of the band without a shadow and with offsets of
    SHADOW_LENGTHS in 8 directions. The best is kept only if it looks like a shadow, not
    like a spare colour the fit can spend on anything: it cuts the residual by SHADOW_GAIN,
    covers SHADOW_MIN_AREA of the band (more than half-shadowed pixels), and is darker
    than the table by SHADOW_MIN_DROP of its luma. On the shadow-free hard train images
    the three together reject nearly every offset (each alone lets through 5-25 %), and
    most never get that far: without enough dark table-side pixels there is no search.
    Returns a Shadow or None."""
    y, pix_t, grad = win.y[sel], win.pix_t[:, sel], win.grad[sel]
    cov, _ = model_terms(lines, pix_t, 1.0, tau, derivs=False)
    A0, _, _ = colour_design(cov, grad, lines)
    C0, _, _ = solve_colours(A0, y, np.ones(len(sel)))
    r0 = y - A0 @ C0
    none = float(np.sum(r0 * r0))
    # a quick no first: too few table-side pixels darker than the shadow-free fit's table
    # to make half of SHADOW_MIN_AREA. Half the drop and half the area of the criteria
    # below, because that fit's table gradient soaks up part of a shadow (at the full
    # criteria this test lost field train p95 0.74 -> 0.84 mm)
    r_l = r0[:, 0]
    s_n = noise_scale(r_l[:, None])
    dark = (cov[0] < 0.5) & (r_l < -max(0.5 * SHADOW_MIN_DROP * abs(C0[0, 0]), 2.0 * s_n))
    if np.mean(dark) < 0.5 * SHADOW_MIN_AREA:
        return None
    # all trial offsets at once: one coverage pass and one batched colour solve (the same
    # per-trial arithmetic as fit(), without a Python loop around small NumPy calls)
    offs = [(r_len * math.cos(a), r_len * math.sin(a))
            for r_len in SHADOW_LENGTHS for a in np.arange(8) * (math.pi / 4)]
    # the shadow's coverage enters only times the table's share 1 - cov_S: where the cube
    # covers the pixel (to 1e-9) it changes no design entry by more than that, so it is
    # computed on the other pixels only (about half the band) and left 0 there
    outside = np.flatnonzero(cov[0] < 1.0 - 1e-9)
    cov_sh = np.zeros((len(offs), len(sel)))
    cov_sh[:, outside] = Shadow.outline_coverages(cam, pose, offs, pix_t[:, outside], tau)
    sse, Cs = fit_shadows(A0, cov[0], grad, y, cov_sh)
    j = int(np.argmin(sse))                     # the first of equal minima, as the loop did
    e, d, C = float(sse[j]), offs[j], Cs[j]
    area = float(np.mean(cov_sh[j] * (1.0 - cov[0]) > 0.5))
    drop = (C[0, 0] - C[-1, 0]) / max(abs(C[0, 0]), 1e-9)     # luma: table vs shadow
    if e > (1.0 - SHADOW_GAIN) * none or area < SHADOW_MIN_AREA or drop < SHADOW_MIN_DROP:
        return None
    return Shadow(cam, pose, d)


def fit_shadows(A0, cov_s, grad, y, cov_sh):
    """shadow_search's plain least-squares fits for T trial shadows at once: the design
    colour_design builds with each shadow coverage (T, N) (the table columns shaded, one
    shadow colour column), solved with unit weights as solve_colours does. Returns (the
    residual sums of squares (T,), the colours (T, m + 1, 3)). Compiled (_fit_shadows_nb):
    one pass per trial and pixel instead of (T, N, m) temporaries; fit_shadows_numpy holds
    the formulas it replaced."""
    T, m = cov_sh.shape[0], A0.shape[1] + 1
    sse, C = np.empty(T), np.empty((T, m, 3))
    if not _fit_shadows_nb(np.ascontiguousarray(A0.T), 1.0 - cov_s, np.ascontiguousarray(grad.T),
                           np.ascontiguousarray(y.T), np.ascontiguousarray(cov_sh), sse, C):
        raise np.linalg.LinAlgError("Singular matrix")
    return sse, C


@njit(cache=True)
def _fit_shadows_nb(A0t, table, gradt, yt, cov_sh, sse, Cs):
    """fit_shadows' trials on the transposed shadow-free design A0t (m - 1, N), gradient
    columns gradt (3, N) and colours yt (3, N): per trial the design (m, N), the ridged
    normal equations (the block of the unshaded columns, the same in every trial, once),
    their solve (_solve_nb) and the residual sum of squares."""
    T, n = cov_sh.shape
    m = A0t.shape[0] + 1
    V = np.empty((m, n))
    for c in range(3, m - 1):
        V[c] = A0t[c]
    fixed = np.zeros((m, m))
    for a in range(3, m - 1):
        for b in range(a, m - 1):
            fixed[a, b] = _dot(V[a], V[b])
    rt = np.empty((3, n))
    for t in range(T):
        for i in range(n):
            sh = table[i] * cov_sh[t, i]
            f = table[i] - sh
            V[0, i] = gradt[0, i] * f
            V[1, i] = gradt[1, i] * f
            V[2, i] = gradt[2, i] * f
            V[m - 1, i] = sh
        AtA = fixed.copy()
        Aty = np.zeros((m, 3))
        for a in range(m):
            for b in range(a, m):
                if a < 3 or b == m - 1:
                    AtA[a, b] = _dot(V[a], V[b])
            for c in range(3):
                Aty[a, c] = _dot(V[a], yt[c])
        for a in range(m):
            AtA[a, a] += RIDGE
            for b in range(a):
                AtA[a, b] = AtA[b, a]
        C, ok = _solve_nb(AtA, Aty)
        if not ok:
            return False
        _residual_nb(V, yt, C, rt)
        sse[t] = _dot(rt[0], rt[0]) + _dot(rt[1], rt[1]) + _dot(rt[2], rt[2])
        Cs[t] = C
    return True


def fit_shadows_numpy(A0, cov_s, grad, y, cov_sh):
    """shadow_search's plain least-squares fits for T trial shadows at once: the design
    colour_design builds with each shadow coverage (T, N) (the table columns shaded, one
    shadow colour column), solved with unit weights as solve_colours does. Returns (the
    residual sums of squares (T,), the colours (T, m + 1, 3)). The NumPy formulas
    fit_shadows compiles (_fit_shadows_nb), kept as the tests' reference."""
    table = 1.0 - cov_s
    sh = table[None, :] * cov_sh                                        # (T, N)
    T, n = cov_sh.shape
    m = A0.shape[1] + 1
    A = np.empty((T, n, m))
    A[:, :, 0:3] = grad[None] * (table[None, :] - sh)[:, :, None]
    A[:, :, 3:m - 1] = A0[None, :, 3:]
    A[:, :, m - 1] = sh
    At = A.transpose(0, 2, 1)
    AtA = At @ A
    AtA[:, np.arange(m), np.arange(m)] += RIDGE
    C = np.linalg.solve(AtA, At @ y)
    r = y[None] - A @ C
    return np.einsum("tnc,tnc->t", r, r), C
