"""The pixels v3 fits: a window around the model's projected corners, with its colours in the
fit's colour space (YCC) and the columns of the linear colour gradient (Window), and within
it the band near the model's edges, less the projected corners (band, band_widths). Its
tuning constants were chosen on train images (hard, easy and field train and corruptions of
them; docs/v3.md, "What was chosen on what").
"""
import numpy as np


BAND_PX = 3.0                 # pixels this close to an edge are fitted (plus BAND_SIGMAS
BAND_SIGMAS = 2.0             # blur widths: a blurred edge reaches further) ...
CORNER_PX = 0.75              # ... unless this close to a projected corner (half-diagonal,
CORNER_SIGMAS = 2.0           # plus CORNER_SIGMAS blur widths, where corners round off)
MIN_BAND = 50                 # fewer fitted pixels than this: keep the initial estimate
# JPEG's RGB -> YCbCr (JFIF, ITU-R BT.601 full range; offsets dropped, the colour model has
# constants). The fit's residual is split into luma and chroma, each group weighted by its
# own noise: a shadow darkens the luma of a near-grey table and hardly moves its chroma,
# and JPEG quantises chroma (stored at half resolution) coarser than luma.
YCC = np.array([[0.299, 0.587, 0.114],
                [-0.168736, -0.331264, 0.5],
                [0.5, -0.418688, -0.081312]])
YCC_INV = np.linalg.inv(YCC)


def band(lines, win, halfwidth, radius):
    """Pixels within `halfwidth` of an edge of S or T -- the only ones whose colour depends on
    the pose -- and not within `radius` of a projected corner, where two edges meet inside
    one pixel and the one-edge coverage is wrong (the edges carry the information anyway)."""
    D0 = lines.K[:, 0, :] @ win.pix_t
    near = ((np.abs(D0[lines.s_cols].max(0)) < halfwidth)
            | (np.abs(D0[0:4].max(0)) < halfwidth))
    c = lines.corners
    lin = np.concatenate([2.0 * c, -(c * c).sum(1)[:, None]], axis=1) @ win.pix_t
    return near & (win.sq - lin.max(0) >= radius * radius)     # |p - c|^2 = |p|^2 - (2 p.c - |c|^2)


def band_widths(sigma):
    """(half-width of the fitted band, radius of the corner exclusion) in px at blur width
    sigma: the blurred profile reaches BAND_SIGMAS sigma further, and a corner rounds off
    over a few sigma. At sigma = 0 these are the unblurred model's 3 px and 0.75 px."""
    return BAND_PX + BAND_SIGMAS * sigma, CORNER_PX + CORNER_SIGMAS * sigma


class Window:
    """The pixels that can matter for the model at one pose: a box around its projected
    corners, with the colours (N, 3) in the fit's colour space YCC, coordinates (3, N) =
    (u, v, 1), |p|^2 and the columns of the linear colour gradient."""

    def __init__(self, rgb, corners, margin):
        H, W = rgb.shape[:2]
        lo = np.floor(corners.min(0) - margin).astype(int)
        hi = np.ceil(corners.max(0) + margin).astype(int) + 1
        u0, v0 = max(lo[0], 0), max(lo[1], 0)
        u1, v1 = max(min(hi[0], W), u0), max(min(hi[1], H), v0)
        self.box = u0, v0, u1, v1
        # the pixel grid filled in place (the values np.mgrid gave, fewer temporaries: a
        # window is built several times per fit)
        nu, nv = u1 - u0, v1 - v0
        self.pix_t = pix_t = np.empty((3, nu * nv))
        pix_t[0].reshape(nv, nu)[:] = np.arange(u0, u1, dtype=np.float64)
        pix_t[1].reshape(nv, nu)[:] = np.arange(v0, v1, dtype=np.float64)[:, None]
        pix_t[2] = 1.0
        u, v = pix_t[0], pix_t[1]
        self.sq = u * u + v * v
        self.y = rgb[v0:v1, u0:u1].reshape(-1, 3).astype(np.float64) @ YCC.T
        # gradient columns centred and scaled to O(1): a well-conditioned colour solve
        uc, vc = 0.5 * (u0 + u1 - 1), 0.5 * (v0 + v1 - 1)
        self.grad = grad = np.empty((nu * nv, 3))
        grad[:, 0] = 1.0
        np.divide(u - uc, 16.0, out=grad[:, 1])
        np.divide(v - vc, 16.0, out=grad[:, 2])

    def band(self, lines, sigma):
        """Indices of the fitting band's pixels for a pose and a blur width."""
        return np.flatnonzero(band(lines, self, *band_widths(sigma)))


def make_window(rgb, lines, sigma):
    """The Window for a pose, with margin for the band the fit uses at blur width sigma."""
    return Window(rgb, lines.corners, band_widths(sigma)[0] + 1.0)
