"""One step of v3's fit: the colours by (weighted) linear least squares for the current
coverages, then one Gauss-Newton step on the pose [, the blur, the shadow offset], the pose
Jacobian projected off what a colour change could explain (variable projection), the pixels
re-weighted by a Cauchy loss on their residual over its expected scale. gauss_newton_step
runs it as one compiled pass (_gn_core_nb and the kernels beside it);
gauss_newton_step_numpy holds the NumPy formulas it replaced, the tests' reference. Its
tuning constants were chosen on train images (hard, easy and field train and corruptions of
them; docs/v3.md, "What was chosen on what"), except EDGE_ERR (its comment).
"""
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from v3.faces import TABLE, TOP, face_columns, face_ridge
from v3.profile import edge_coverages, profile_table


RIDGE = 1e-6                  # colour solve: keeps a sub-pixel wall's colour defined
ROBUST_C = 2.385              # Cauchy constant, in robust scales: 95 % Gaussian efficiency
ROBUST_INNER = 3              # weight re-estimations per Gauss-Newton step
SCALE_FLOOR = 1.0             # 8-bit levels: the noise scale is never taken below this
EDGE_ERR = 0.5                # an edge pixel's error scale, in units of the edge's colour
                              # step: 4 samples quantise its coverage to quarters, to halves
                              # when two share a row (an axis-aligned edge), so errors reach
                              # 1/4 of the step; at a scale of 1/2 such a pixel keeps a weight
                              # >= 0.96. Chosen on easy VAL, not train: moved from 1/4 because
                              # that put easy val p95 at 0.138 mm (0.129 at 1/2; commit
                              # 1867a0c); on easy train 1/4 gave p95 0.194 mm, 1/2 0.158
EDGE_SIGMA0 = (4.0 * math.pi ** 1.5) ** (-1.0 / 3.0)   # 0.356 px: see edge_var
CHI2_MEDIAN = {1: 0.454936, 2: 1.386294, 3: 2.365974}  # medians of chi-square(c)
CHI2_MEDIAN_1, CHI2_MEDIAN_2 = CHI2_MEDIAN[1], CHI2_MEDIAN[2]   # the compiled step's
# the channel groups the residual is split into and weighted by (v3.band.YCC's rows):
GROUPS = (slice(0, 1), slice(1, 3))     # luma, chroma


def colour_design(cov, grad, lines, cov_sh=None, ext=None):
    """The linear colour model's design matrix A (N, 6 + walls [+ 1] [+ E]): table gradient
    (1 - cov_S) [(1 - cov_Sh)], top gradient cov_T, one column per visible wall [split by
    the wall-wall edge] [, the shadow's colour (1 - cov_S) cov_Sh: the cube hides the
    shadow behind it] [, the face model's columns ext = face_columns(...): each its face's
    coverage times its basis row]. Also returns the wall coverage and the first wall's
    share (None unless two walls show)."""
    n = len(grad)
    cov_w = np.maximum(cov[0] - cov[1], 0.0)                   # the walls: S minus T
    nw = 2 if lines.split is not None else min(len(lines.walls), 1)
    n_ext = 0 if ext is None else len(ext[0])
    ish = 6 + nw                                               # the shadow's column
    A = np.empty((n, ish + (cov_sh is not None) + n_ext))
    table = 1.0 - cov[0]
    if cov_sh is not None:
        A[:, ish] = table * cov_sh
        table = table - A[:, ish]
    np.multiply(grad, table[:, None], out=A[:, 0:3])
    np.multiply(grad, cov[1][:, None], out=A[:, 3:6])
    g = None
    if nw == 2:
        g = cov[2] if lines.split_first else 1.0 - cov[2]     # share of wall w0
        np.multiply(cov_w, g, out=A[:, 6])
        np.subtract(cov_w, A[:, 6], out=A[:, 7])
    elif nw:
        A[:, 6] = cov_w
    base = ish + (cov_sh is not None)
    for e in range(n_ext):
        f = ext[0][e]
        fc = table if f == TABLE else cov[1] if f == TOP else A[:, 4 + f]   # wall k: 6 + k
        A[:, base + e] = fc * ext[1][e]
    return A, cov_w, g


def noise_scale(r, floor=SCALE_FLOOR):
    """Robust per-channel noise sigma of residual rows r (N, c): the median of the squared
    row norm over the median of a chi-square with c degrees of freedom (exact for Gaussian
    noise, unmoved by a minority of outliers), floored at `floor` levels (8-bit rounding
    alone gives 0.3)."""
    e2 = np.einsum("ij,ij->i", r, r)
    k = len(e2) // 2
    med = float(np.partition(e2, k)[k])            # the upper median: no interpolation
    return max(math.sqrt(med / CHI2_MEDIAN[r.shape[1]]), floor)


def cauchy_weights(q):
    """IRLS weights for squared normalised residuals q (each pixel's residual over its
    expected scale, summed over channels): Cauchy w = 1 / (1 + q / c^2)."""
    return 1.0 / (1.0 + q * (1.0 / ROBUST_C ** 2))


def solve_colours(A, y, w, ext_ridge=None):
    """Weighted least-squares colours C (k, channels), the normal matrix A^T W A (ridged;
    the last columns, the face model's, by ext_ridge (E,) more: v3.faces.face_ridge) and
    W A."""
    Aw = A * w[:, None]
    AtA = Aw.T @ A
    AtA.flat[::A.shape[1] + 1] += RIDGE
    if ext_ridge is not None and len(ext_ridge):
        k, e = A.shape[1], len(ext_ridge)
        AtA[np.arange(k - e, k), np.arange(k - e, k)] += ext_ridge
    return np.linalg.solve(AtA, Aw.T @ y), AtA, Aw


def edge_var(C, edge, nw, tau, edge2=None):
    """Per pixel, the model's expected squared error on the channels of colours C (m, c):
    EDGE_ERR of the colour step of each edge it straddles (edge-ness 4 cov (1 - cov) of S
    and T; steps at the window centre, where the gradient columns are (1, 0, 0)). A camera
    blur averages the 4-sample quantisation along an edge away: a line of independent
    per-pixel errors blurred by a Gaussian of width sigma keeps a fraction
    (4 pi^1.5 sigma^3)^-1/2 of its standard deviation (1 for sigma below 0.36 px).
    edge2: edge squared, when the caller has it (a step needs it four times)."""
    c_w = C[6:6 + nw].mean(0) if nw else C[3]
    step_s, step_t = np.sum((c_w - C[0]) ** 2), np.sum((C[3] - c_w) ** 2)
    att = min(1.0, (EDGE_SIGMA0 ** 2 / max(tau, 1e-12)) ** 0.75)     # (sigma0 / sigma)^1.5
    e2 = edge * edge if edge2 is None else edge2
    return (EDGE_ERR * att) ** 2 * (e2[0] * step_s + e2[1] * step_t)


def normalised(r, C, edge, nw, tau, edge2=None):
    """Per pixel, the squared residual over its expected scale, summed over the channel
    groups: each group's noise (noise_scale of its channels) plus the model's own error on
    edges (edge_var). Returns it and the groups' noise sigmas, which also weight the groups
    in the pose step. edge2: edge squared (edge_var)."""
    q = np.zeros(len(r))
    s_n = []
    e2 = edge * edge if edge2 is None else edge2
    for sl in GROUPS:
        s = noise_scale(r[:, sl])
        q += np.einsum("ij,ij->i", r[:, sl], r[:, sl]) / (s * s + edge_var(C[:, sl], edge, nw,
                                                                            tau, e2))
        s_n.append(s)
    return q, s_n


@dataclass
class Design:
    """The colour model at one pose on a set of pixels: the design matrix A (N, m) and what
    its pose derivative needs -- the coverages of S, T [, the split] (k, N), their
    derivatives (N, k, p), the shadow's [coverage (N,), derivatives (N, p)], the wall
    coverage, the first wall's share, the wall count and the edge-ness 4 cov (1 - cov) of
    S and T (2, N)."""
    A: np.ndarray
    cov: np.ndarray
    dcov: np.ndarray
    csh: np.ndarray
    dcsh: np.ndarray
    cov_w: np.ndarray
    g: np.ndarray
    nw: int
    edge: np.ndarray
    split_first: bool
    ext: tuple = None

    def face_colours(self, C, grad):
        """Per pixel, the colours (N, 3) of the table, the top face and the walls w0, w1
        (None when absent): the base design's plus the face model's columns."""
        c = [grad @ C[0:3], grad @ C[3:6],
             np.broadcast_to(C[6], (len(grad), 3)) if self.nw else None,
             np.broadcast_to(C[7], (len(grad), 3)) if self.nw == 2 else None]
        if self.ext is not None:
            base = 6 + self.nw + (self.csh is not None)
            for e, (f, row) in enumerate(zip(*self.ext)):
                c[f] = c[f] + row[:, None] * C[base + e]
        return c

    def model_jacobian(self, C, grad):
        """d model / d theta at fixed colours C (m, 3): (N, 3, p). The image is linear in
        the coverages, y = table (1 - S)(1 - Sh) + shadow (1 - S) Sh + top T + walls
        max(S - T, 0) [g, 1 - g], so it is a sum over coverages of (d y / d cov) (d cov /
        d theta). Each face's colour is its own at the pixel (face_colours): the face
        model's fields are functions of the image position within a step (a wall's
        direction is taken at the step's pose), so they add no pose derivative."""
        c_table, c_top, c_w0, c_w1 = self.face_colours(C, grad)
        ish = 6 + self.nw
        table = c_table
        if self.csh is not None:
            table = c_table + self.csh[:, None] * (C[ish] - c_table)
        dS, dT = -table, c_top
        if self.nw:
            act = (self.cov[0] - self.cov[1] > 0.0)[:, None]      # max(S - T, 0) not clipped
            c_w = c_w0 if self.nw == 1 else c_w1 + self.g[:, None] * (c_w0 - c_w1)
            dS = dS + act * c_w
            dT = dT - act * c_w
        J = dS[:, :, None] * self.dcov[:, None, 0, :] + dT[:, :, None] * self.dcov[:, None, 1, :]
        if self.nw == 2:
            dg = self.dcov[:, 2] if self.split_first else -self.dcov[:, 2]
            J += (self.cov_w[:, None] * (c_w0 - c_w1))[:, :, None] * dg[:, None, :]
        if self.csh is not None:
            J += ((1.0 - self.cov[0])[:, None] * (C[ish] - c_table))[:, :, None] \
                * self.dcsh[:, None, :]
        return J


def design_terms(lines, pix_t, grad, pix_size, tau, d_tau, shadow=None, face_model="flat"):
    """The Design on pixels pix_t: coverages and their derivatives w.r.t. (x, y, yaw
    [, tau] [, d_x, d_y]), the colour design matrix (with the face model's columns)."""
    groups = [lines.s_cols, np.arange(4)] + ([[lines.split]] if lines.split is not None else [])
    # with a shadow, the cube's coverages get zero derivatives w.r.t. its offset (2 columns)
    cov, dcov = edge_coverages(lines.K, groups, profile_table(lines.nabs, pix_size), pix_t,
                               tau, True, d_tau, 2 if shadow is not None else 0)
    csh = dcsh = None
    if shadow is not None:
        csh, dcsh = shadow.coverage(pix_t, pix_size, tau, d_tau)
    nw = 2 if lines.split is not None else min(len(lines.walls), 1)
    ext = face_columns(face_model, lines, grad, pix_t)
    A, cov_w, g = colour_design(cov, grad, lines, csh, ext)
    edge = np.stack([4.0 * cov[0] * (1.0 - cov[0]), 4.0 * cov[1] * (1.0 - cov[1])])
    return Design(A, cov, dcov, csh, dcsh, cov_w, g, nw, edge,
                  bool(getattr(lines, "split_first", False)), ext)


@dataclass
class Step:
    """One Gauss-Newton step's result: the parameter update delta (x, y, yaw [, tau]
    [, d_x, d_y]), the residual (N, 3) and IRLS weights (N,) it was computed with, the
    robust noise scale (levels, per channel over both groups) and the colours (m, 3)."""
    delta: np.ndarray
    r: np.ndarray
    w: np.ndarray
    scale: float
    C: np.ndarray


def gauss_newton_step(win, sel, lines, pix_size, tau=0.0, fit_tau=False, robust=True,
                      shadow=None, w0=None, face_model="flat"):
    """Solve the colours for the current coverages (weighted linear least squares, the
    weights re-estimated ROBUST_INNER times when robust, once when w0 gives the previous
    step's weights on the same pixels), then take one Gauss-Newton step on (x, y, yaw
    [, tau] [, shadow d_x, d_y]) for the weighted residual of the band `sel` of Window
    `win`. The channel groups (luma, chroma) share the coverages and the design, so one
    solve gives all colours; each group is weighted by its inverse noise variance
    (maximum likelihood when their noise differs): a shadow darkens luma and leaves chroma
    nearly alone, JPEG quantises chroma coarser than luma. face_model: the colour field of
    each face (v3.faces.FACE_MODELS; "flat", the base design). Returns a Step.
    Everything after the design is one compiled pass (_gn_core_nb): the formulas of
    gauss_newton_step_numpy, which it replaced (~25 small NumPy calls per step, whose
    overhead, not their arithmetic, was most of a step); the tests compare the two."""
    grad, pix_t = win.grad[sel], win.pix_t[:, sel]
    # design_terms' coverages; its colour design, wall terms and edge-ness are built by
    # _colour_design_nb straight into the transposed layout the step's kernel reads
    groups = [lines.s_cols, np.arange(4)] + ([[lines.split]] if lines.split is not None else [])
    cov, dcov = edge_coverages(lines.K, groups, profile_table(lines.nabs, pix_size), pix_t,
                               tau, True, fit_tau, 2 if shadow is not None else 0)
    has_sh = shadow is not None
    if has_sh:
        csh, dcsh = shadow.coverage(pix_t, pix_size, tau, fit_tau)
        dcsh = np.ascontiguousarray(dcsh)
    else:
        csh, dcsh = np.zeros(1), np.zeros((1, 1))
    nw = 2 if lines.split is not None else min(len(lines.walls), 1)
    split_first = bool(getattr(lines, "split_first", False))
    n = len(sel)
    e_face, e_basis = face_columns(face_model, lines, grad, pix_t)
    At, cov_w, g, edge = (np.empty((6 + nw + has_sh + len(e_face), n)), np.empty(n),
                          np.empty(n), np.empty((2, n)))
    _colour_design_nb(cov, grad, nw, split_first, csh, has_sh, e_face, e_basis, At, cov_w, g,
                      edge)
    inner = 0 if not robust else ROBUST_INNER if w0 is None else 1
    w = np.ones(n) if w0 is None else np.array(w0, np.float64)
    delta, rt, C, scale, ok = _gn_core_nb(
        At, np.ascontiguousarray(win.y[sel].T), grad, cov, dcov, csh, dcsh, has_sh, cov_w, g,
        nw, split_first, edge, float(tau), w, inner, e_face, e_basis, face_ridge(e_face))
    if not ok:
        raise np.linalg.LinAlgError("Singular matrix")
    return Step(delta, rt.T, w, scale, C)


@njit(cache=True)
def _colour_design_nb(cov, grad, nw, split_first, csh, has_sh, e_face, e_basis, At, cov_w, g,
                      edge):
    """colour_design and design_terms' edge-ness, element by element the same formulas,
    written transposed: At (m, N) the design, cov_w the wall coverage, g the first wall's
    share (when two walls show), edge (2, N) = 4 cov (1 - cov) of S and T; the face model's
    columns (face_columns: faces e_face, basis rows e_basis (E, N)) last."""
    ish = 6 + nw
    base = ish + has_sh
    for i in range(cov.shape[1]):
        c0, c1 = cov[0, i], cov[1, i]
        cw = max(c0 - c1, 0.0)
        cov_w[i] = cw
        table = 1.0 - c0
        if has_sh:
            At[ish, i] = table * csh[i]
            table = table - At[ish, i]
        for c in range(3):
            At[c, i] = grad[i, c] * table
            At[3 + c, i] = grad[i, c] * c1
        if nw == 2:
            share = cov[2, i] if split_first else 1.0 - cov[2, i]
            g[i] = share
            At[6, i] = cw * share
            At[7, i] = cw - At[6, i]
        elif nw == 1:
            At[6, i] = cw
        for e in range(e_face.shape[0]):
            f = e_face[e]
            fc = table if f == 0 else c1 if f == 1 else At[4 + f, i]     # wall k: 6 + k
            At[base + e, i] = fc * e_basis[e, i]
        edge[0, i] = 4.0 * c0 * (1.0 - c0)
        edge[1, i] = 4.0 * c1 * (1.0 - c1)


@njit(cache=True)
def _solve_nb(M, rhs):
    """M^-1 rhs (rhs (p, k)) by Gaussian elimination with partial pivoting (LAPACK gesv's
    method, which np.linalg.solve calls; numba's own solve needs SciPy). ok False on an
    exactly singular M, as gesv."""
    p, k = M.shape[0], rhs.shape[1]
    a, b = M.copy(), rhs.copy()
    for c in range(p):
        piv, big = c, abs(a[c, c])
        for i in range(c + 1, p):
            if abs(a[i, c]) > big:
                piv, big = i, abs(a[i, c])
        if big == 0.0:
            return b, False
        if piv != c:
            for j in range(p):
                a[c, j], a[piv, j] = a[piv, j], a[c, j]
            for j in range(k):
                b[c, j], b[piv, j] = b[piv, j], b[c, j]
        inv = 1.0 / a[c, c]
        for i in range(c + 1, p):
            f = a[i, c] * inv
            for j in range(c + 1, p):
                a[i, j] -= f * a[c, j]
            for j in range(k):
                b[i, j] -= f * b[c, j]
    for c in range(p - 1, -1, -1):
        for j in range(k):
            t = b[c, j]
            for i in range(c + 1, p):
                t -= a[c, i] * b[i, j]
            b[c, j] = t / a[c, c]
    return b, True


# The step's sums over pixels are dot products along the pixel axis, the arrays pixel-last
# (column-major designs): with fastmath LLVM vectorises them (the sums' order, hence their
# last bits, differ from BLAS's: the answers agree to ~1e-12, the tests check).
@njit(cache=True, fastmath=True)
def _wdot(x, y, w):
    t = 0.0
    for i in range(x.shape[0]):
        t += x[i] * y[i] * w[i]
    return t


@njit(cache=True, fastmath=True)
def _dot(x, y):
    t = 0.0
    for i in range(x.shape[0]):
        t += x[i] * y[i]
    return t


@njit(cache=True)
def _colours_nb(At, yt, w, ext_ridge):
    """solve_colours on the transposed design At (m, N), colours yt (3, N): C = (A^T W A +
    RIDGE [+ ext_ridge (E,) on the last E columns, the face model's])^-1 A^T W y, and the
    ridged normal matrix."""
    m = At.shape[0]
    AtA = np.zeros((m, m))
    Aty = np.zeros((m, 3))
    for a in range(m):
        for b in range(a, m):
            AtA[a, b] = _wdot(At[a], At[b], w)
        for c in range(3):
            Aty[a, c] = _wdot(At[a], yt[c], w)
    for a in range(m):
        AtA[a, a] += RIDGE
        for b in range(a):
            AtA[a, b] = AtA[b, a]
    n_ext = ext_ridge.shape[0]
    for e in range(n_ext):
        AtA[m - n_ext + e, m - n_ext + e] += ext_ridge[e]
    C, ok = _solve_nb(AtA, Aty)
    return C, AtA, ok


@njit(cache=True, fastmath=True)
def _residual_nb(At, yt, C, rt):
    """rt = y - A C, transposed (3, N)."""
    m, n = At.shape
    for c in range(3):
        for i in range(n):
            rt[c, i] = yt[c, i]
        for a in range(m):
            k = C[a, c]
            for i in range(n):
                rt[c, i] -= k * At[a, i]


@njit(cache=True)
def _noise_nb(rt, c0, c1, chi2, e2):
    """noise_scale of channels c0:c1 of rt (3, N) (chi2: CHI2_MEDIAN of their count); e2
    scratch (N,)."""
    n = rt.shape[1]
    for i in range(n):
        t = 0.0
        for c in range(c0, c1):
            t += rt[c, i] * rt[c, i]
        e2[i] = t
    k = n // 2
    med = np.partition(e2, k)[k]
    return max(math.sqrt(med / chi2), SCALE_FLOOR)


@njit(cache=True)
def _gn_core_nb(At, yt, grad, cov, dcov, csh, dcsh, has_sh, cov_w, g, nw, split_first, edge,
                tau, w, inner, e_face, e_basis, ext_ridge):
    """gauss_newton_step_numpy after the design, in one pass: `inner` Cauchy re-weightings
    (normalised, edge_var, cauchy_weights), the final colours, residual and group noise,
    the model Jacobian at fixed colours (Design.model_jacobian), its projection off the
    colour columns (variable projection), the weighted normal equations and their solve.
    At (m, N) and yt (3, N) are the design and colours transposed, the face model's
    columns (e_face, e_basis, ridged by ext_ridge) last; w (N,) is updated in place to
    the step's weights.
    Returns (delta, residual (3, N), C, scale, ok)."""
    m, n = At.shape
    n_ext = e_face.shape[0]
    ish = 6 + nw                        # the shadow's colour row
    base = ish + has_sh                 # the face model's first
    p = dcov.shape[2]
    rt = np.empty((3, n))
    e2 = np.empty(n)
    att = min(1.0, (EDGE_SIGMA0 ** 2 / max(tau, 1e-12)) ** 0.75)
    kvar = (EDGE_ERR * att) ** 2
    lo = (0, 1)
    hi = (1, 3)
    chi = (CHI2_MEDIAN_1, CHI2_MEDIAN_2)
    for _ in range(inner):
        C, _AtA, ok = _colours_nb(At, yt, w, ext_ridge)
        if not ok:
            return np.zeros(p), rt, C, 0.0, False
        _residual_nb(At, yt, C, rt)
        q = np.zeros(n)
        for gi in range(2):
            s = _noise_nb(rt, lo[gi], hi[gi], chi[gi], e2)
            step_s, step_t = 0.0, 0.0
            for c in range(lo[gi], hi[gi]):
                if nw:
                    cw = 0.0
                    for j in range(6, 6 + nw):
                        cw += C[j, c]
                    cw /= nw
                else:
                    cw = C[3, c]
                step_s += (cw - C[0, c]) ** 2
                step_t += (C[3, c] - cw) ** 2
            for i in range(n):
                var = kvar * (edge[0, i] * edge[0, i] * step_s + edge[1, i] * edge[1, i] * step_t)
                t = 0.0
                for c in range(lo[gi], hi[gi]):
                    t += rt[c, i] * rt[c, i]
                q[i] += t / (s * s + var)
        for i in range(n):
            w[i] = 1.0 / (1.0 + q[i] * (1.0 / ROBUST_C ** 2))
    C, AtA, ok = _colours_nb(At, yt, w, ext_ridge)
    if not ok:
        return np.zeros(p), rt, C, 0.0, False
    _residual_nb(At, yt, C, rt)
    s0 = _noise_nb(rt, 0, 1, CHI2_MEDIAN_1, e2)
    s1 = _noise_nb(rt, 1, 3, CHI2_MEDIAN_2, e2)
    scale = math.sqrt((s0 * s0 * 1 + s1 * s1 * 2) / 3.0)
    # the model Jacobian at fixed colours, as Design.model_jacobian, row c * p + j (3p, N)
    Jt = np.empty((3 * p, n))
    sgn = 1.0 if split_first else -1.0
    dS = np.empty(3)
    dT = np.empty(3)
    ct = np.empty(3)
    dw = np.empty(3)
    fcol = np.zeros(4)                  # one pixel's face colours: table, top, w0, w1
    for i in range(n):
        for c in range(3):
            # each face's colour at this pixel: the base design's, plus the face model's
            # terms (none for "flat": the same arithmetic as before it)
            fcol[0] = grad[i, 0] * C[0, c] + grad[i, 1] * C[1, c] + grad[i, 2] * C[2, c]
            fcol[1] = grad[i, 0] * C[3, c] + grad[i, 1] * C[4, c] + grad[i, 2] * C[5, c]
            if nw:
                fcol[2] = C[6, c]
            if nw == 2:
                fcol[3] = C[7, c]
            for e in range(n_ext):
                fcol[e_face[e]] += e_basis[e, i] * C[base + e, c]
            c_table, c_top = fcol[0], fcol[1]
            ct[c] = c_table
            dw[c] = fcol[2] - fcol[3]
            table = c_table
            if has_sh:
                table = c_table + csh[i] * (C[ish, c] - c_table)
            dS[c], dT[c] = -table, c_top
            if nw and cov[0, i] - cov[1, i] > 0.0:
                c_w = fcol[2] if nw == 1 else fcol[3] + g[i] * (fcol[2] - fcol[3])
                dS[c] += c_w
                dT[c] -= c_w
        for c in range(3):
            for j in range(p):
                v = dS[c] * dcov[i, 0, j] + dT[c] * dcov[i, 1, j]
                if nw == 2:
                    v += (cov_w[i] * dw[c]) * (sgn * dcov[i, 2, j])
                if has_sh:
                    v += ((1.0 - cov[0, i]) * (C[ish, c] - ct[c])) * dcsh[i, j]
                Jt[c * p + j, i] = v
    # variable projection: J - A (A^T W A)^-1 (W A)^T J (Kaufman)
    AtJ = np.zeros((m, 3 * p))
    for a in range(m):
        for k in range(3 * p):
            AtJ[a, k] = _wdot(At[a], Jt[k], w)
    X, ok = _solve_nb(AtA, AtJ)
    if not ok:
        return np.zeros(p), rt, C, 0.0, False
    _project_nb(Jt, At, X)
    H = np.zeros((p, p))
    b = np.zeros((p, 1))
    cw = (1.0 / (s0 * s0), 1.0 / (s1 * s1), 1.0 / (s1 * s1))
    for c in range(3):
        for j in range(p):
            for k in range(j, p):
                H[j, k] += cw[c] * _wdot(Jt[c * p + j], Jt[c * p + k], w)
            b[j, 0] += cw[c] * _wdot(Jt[c * p + j], rt[c], w)
    dmax = H[0, 0]
    for j in range(p):
        dmax = max(dmax, H[j, j])
        for k in range(j):
            H[j, k] = H[k, j]
    ridge = 1e-9 * max(dmax, 1e-30)
    for j in range(p):
        H[j, j] += ridge
    d, ok = _solve_nb(H, b)
    return d[:, 0], rt, C, scale, ok


@njit(cache=True, fastmath=True)
def _project_nb(Jt, At, X):
    """Jt -= (A X)^T in place."""
    m, n = At.shape
    for k in range(Jt.shape[0]):
        for a in range(m):
            x = X[a, k]
            for i in range(n):
                Jt[k, i] -= x * At[a, i]


def gauss_newton_step_numpy(win, sel, lines, pix_size, tau=0.0, fit_tau=False, robust=True,
                            shadow=None, w0=None, face_model="flat"):
    """Solve the colours for the current coverages (weighted linear least squares, the
    weights re-estimated ROBUST_INNER times when robust, once when w0 gives the previous
    step's weights on the same pixels), then take one Gauss-Newton step on (x, y, yaw
    [, tau] [, shadow d_x, d_y]) for the weighted residual of the band `sel` of Window
    `win`. The channel groups (luma, chroma) share the coverages and the design, so one
    solve gives all colours; each group is weighted by its inverse noise variance
    (maximum likelihood when their noise differs): a shadow darkens luma and leaves chroma
    nearly alone, JPEG quantises chroma coarser than luma. Returns a Step.
    The NumPy formulas gauss_newton_step compiles (_gn_core_nb); kept as the reference the
    tests compare it with."""
    grad = win.grad[sel]
    des = design_terms(lines, win.pix_t[:, sel], grad, pix_size, tau, fit_tau, shadow,
                       face_model)
    A, edge, nw = des.A, des.edge, des.nw
    ridge = face_ridge(des.ext[0])
    y = win.y[sel]
    n, m = A.shape
    w = np.ones(n) if w0 is None else w0
    edge2 = edge * edge                     # the same for every re-weighting of this step
    for _ in range(0 if not robust else ROBUST_INNER if w0 is None else 1):
        C, _, _ = solve_colours(A, y, w, ridge)
        w = cauchy_weights(normalised(y - A @ C, C, edge, nw, tau, edge2)[0])
    C, AtA, Aw = solve_colours(A, y, w, ridge)
    r = y - A @ C
    s_n = [noise_scale(r[:, sl]) for sl in GROUPS]       # normalised's sigmas, without its q
    scale = math.sqrt(sum(s * s * (sl.stop - sl.start) for s, sl in zip(s_n, GROUPS)) / 3.0)
    # variable projection: d model / d theta at fixed colours is dA/d theta @ C; the colours
    # re-fit after any pose change, so only the part no colour change can mimic (in the
    # weighted metric) moves the pose (Kaufman's approximation)
    p = des.dcov.shape[2]
    J = des.model_jacobian(C, grad).reshape(n, -1)
    J = (J - A @ np.linalg.solve(AtA, Aw.T @ J)).reshape(n, 3, p)
    cw = np.empty(3)
    for s, sl in zip(s_n, GROUPS):
        cw[sl] = 1.0 / (s * s)
    wJ = J * (w[:, None] * cw[None, :])[:, :, None]
    wJ2 = wJ.reshape(-1, p)                 # sums over pixels and channels as one product
    H = J.reshape(-1, p).T @ wJ2
    b = wJ2.T @ r.reshape(-1)
    # a parameter no pixel depends on (a shadow whose far side is outside the band) gets
    # no step instead of a singular system
    H.flat[::p + 1] += 1e-9 * max(float(H.diagonal().max()), 1e-30)
    return Step(np.linalg.solve(H, b), r, w, scale, C)
