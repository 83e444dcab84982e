"""The camera response: the image v3's colour model is fitted to, the camera's values decoded
to linear intensity (linearised), and for a camera whose curve nobody gives
(responses.ESTIMATED_RESPONSE) a power law's gamma read from each image's edge pixels
(estimate_gamma), then bent by a monotone toe and shoulder where the same edge pixels ask for
it (estimate_curve: S-shaped film curves; docs/v3.md, "An unknown camera"). The gamma prior's
width was chosen on pbr and hard train (python analyses/gamma_check.py), the bend's on
synthetic S-curve images and film-curve dev renders of train draws (docs/v3.md).
"""
import numpy as np

from common import UserError
from responses import ESTIMATED_RESPONSE, RESPONSE_NAMES, RESPONSES, gamma_to_linear


GAMMA_GRID = np.round(np.arange(1.0, 3.0 + 1e-9, 0.05), 2)   # the power laws searched
GAMMA_STEP_LEVELS = 24.0      # a profile's two ends differ by more than this (8-bit levels)
GAMMA_SLACK_LEVELS = 2.0      # ... and its middle lies between them, within this, per channel
GAMMA_SCALE_LEVELS2 = 16.0    # Cauchy scale of a middle's squared offset (3 channels, levels^2)
GAMMA_MIN_PROFILES = 10       # fewer profiles than this: the prior's gamma
GAMMA_MAX_PROFILES = 600      # more: an even subsample (the cost is linear in the count)
GAMMA_PRIOR = 2.2             # the prior: a Gaussian on gamma around the usual display gamma,
GAMMA_PRIOR_SD = 1.0          # this wide (chosen on pbr and hard train by analyses/gamma_check.py's
                              # rule, docs/v3.md: 0.5 until the fit bent its power law, 1.0 since);
                              # it decides only where the image cannot: two equal channels


def edge_profiles(rgb):
    """Three-pixel profiles across colour edges, rows and columns: (a, m, b), each (n, 3)
    floats in [0, 1], the ends a and b differing by more than GAMMA_STEP_LEVELS in some
    channel and the middle m between them (GAMMA_SLACK_LEVELS) in every channel: a pixel
    on an edge, its two neighbours on either side."""
    v = np.asarray(rgb, np.float32)
    out = [[], [], []]
    for a, m, b in ((v[:, :-2], v[:, 1:-1], v[:, 2:]), (v[:-2], v[1:-1], v[2:])):
        step = np.abs(b - a).max(-1) > GAMMA_STEP_LEVELS
        lo, hi = np.minimum(a, b) - GAMMA_SLACK_LEVELS, np.maximum(a, b) + GAMMA_SLACK_LEVELS
        sel = step & ((m >= lo) & (m <= hi)).all(-1)
        for o, x in zip(out, (a, m, b)):
            o.append(x[sel].astype(np.float64))
    a, m, b = (np.concatenate(o) / 255.0 for o in out)
    if len(a) > GAMMA_MAX_PROFILES:
        keep = np.linspace(0, len(a) - 1, GAMMA_MAX_PROFILES).round().astype(int)
        a, m, b = a[keep], m[keep], b[keep]
    return a, m, b


def gamma_cost(a, m, b, grid=GAMMA_GRID):
    """The negative log-likelihood of each gamma in grid (len(grid),) given edge profiles.
    A pixel on an edge integrates the two surfaces beside it, so in linear intensity its
    colour is a combination of theirs, alpha A + beta B: alpha + beta = 1 for two flat
    colours, not 1 where one side is shaded (a bevel, a wall, a soft shadow), and a shade
    is the same colour times a factor under a white light. So the decoded middle must lie in
    the plane through 0 spanned by the decoded ends; under another gamma the channels bend
    differently and it leaves the plane. The offset is measured where the noise is, in the
    camera's values: the middle's projection onto the plane encoded back through the same
    gamma, minus the middle, a Cauchy loss (two such profiles in one colour pair do not
    pull twice as hard as one pair's noise). A grey table and a cube with two equal
    channels span the same plane under every gamma: such an image leaves the cost flat."""
    g = grid[:, None, None]
    with np.errstate(divide="ignore"):                          # log 0 = -inf: decodes to 0
        la, lm, lb = (np.log(x)[None] for x in (a, m, b))
    A, M, B = np.exp(g * la), np.exp(g * lm), np.exp(g * lb)     # decoded: (G, n, 3)
    aa, bb, ab = (A * A).sum(-1), (B * B).sum(-1), (A * B).sum(-1)
    am, bm = (A * M).sum(-1), (B * M).sum(-1)
    det = aa * bb - ab * ab + 1e-12
    alpha, beta = (bb * am - ab * bm) / det, (aa * bm - ab * am) / det
    proj = np.exp(np.log(np.maximum(alpha[..., None] * A + beta[..., None] * B, 1e-300)) / g)
    q = ((proj - m[None]) ** 2).sum(-1) * 255.0 ** 2             # levels^2
    return 2.0 * np.log1p(q / GAMMA_SCALE_LEVELS2).sum(-1)


def estimate_gamma(rgb):
    """The camera's gamma from one uint8 RGB image (responses.ESTIMATED_RESPONSE): the
    minimum over GAMMA_GRID of gamma_cost plus the prior's (a Gaussian, GAMMA_PRIOR,
    GAMMA_PRIOR_SD), refined by a parabola through the best point and its neighbours.
    Reads only the image: no pose, no fit."""
    a, m, b = edge_profiles(rgb)
    if len(a) < GAMMA_MIN_PROFILES:
        return GAMMA_PRIOR
    J = gamma_cost(a, m, b) + (GAMMA_GRID - GAMMA_PRIOR) ** 2 / (2.0 * GAMMA_PRIOR_SD ** 2)
    k = int(np.argmin(J))
    if not 0 < k < len(GAMMA_GRID) - 1:
        return float(GAMMA_GRID[k])
    y0, y1, y2 = J[k - 1:k + 2]
    den = y0 - 2.0 * y1 + y2
    off = 0.5 * (y0 - y2) / den if den > 0 else 0.0
    return float(GAMMA_GRID[k] + off * (GAMMA_GRID[1] - GAMMA_GRID[0]))


# --- the film-curve family: a power law bent by a smooth, monotone toe and shoulder ---------
CURVE_KNOTS = np.linspace(0.0, 1.0, 5)   # where the bend's log-slope factor is set (the first
                                         # is pinned at 0: a constant factor is only a scale);
                                         # 4, 5, 7 knots on the tests' S-curve images: decode
                                         # error median 0.45, 0.12, 0.35 (log-ratio, 8 images)
CURVE_PRIOR_SD = 1.0          # Gaussian prior on each knot's log-slope factor: 0.5, 1, 2 on
                              # the same images gave 0.20, 0.12, 0.21
CURVE_GAIN = 12.0             # the bent curve replaces the power law only when it lowers the
                              # cost (prior included) by more than this: 4 parameters more, ~3
                              # units of cost each (a deviance); with it no power-law or sRGB
                              # image of the tests bends, 3 % of hard train's first 100 and
                              # 10 % of pbr train's first 40 do; on the film-curve dev renders
                              # (first 150, prior sd 0.5) v3's median was 0.081 mm at 12, 0.080
                              # with none, 0.088 never bent
CURVE_ITERS = 300             # Nelder-Mead evaluations at most (800 found the same minima on
                              # the tests' S-curve images; 150 a little worse on one of 8)
LEVELS = np.arange(256) / 255.0


def curve_lut(gamma, bend=None):
    """A monotone decode as a 256-entry table (camera level -> linear, 0 -> 0, 255 -> 1): the
    power law's increments from level to level, each times exp(g), g the piecewise-linear
    function through (CURVE_KNOTS, (0, *bend)). Every increment is positive, so the curve is
    monotone for any bend; bend None or zeros is the power law exactly (to rounding). A g
    rising to the top is a shoulder (the encode compressed highlights: the decode expands
    them), one high at the bottom a toe (crushed shadows), both an S-curve's inverse."""
    inc = np.diff(LEVELS ** gamma)
    if bend is not None:
        inc = inc * np.exp(np.interp(0.5 * (LEVELS[1:] + LEVELS[:-1]), CURVE_KNOTS,
                                     np.concatenate([[0.0], bend])))
    lut = np.concatenate([[0.0], np.cumsum(inc)])
    return lut / lut[-1]


def curve_cost(ia, im, ib, lut):
    """gamma_cost for any monotone decode `lut` (256,), on the profiles as integer levels
    (n, 3): the middle's projection onto the plane of the decoded ends, encoded back through
    the curve's inverse (interpolated in the table), against the middle, the same Cauchy
    loss. A scalar."""
    A, M, B = lut[ia], lut[im], lut[ib]
    aa, bb, ab = (A * A).sum(-1), (B * B).sum(-1), (A * B).sum(-1)
    am, bm = (A * M).sum(-1), (B * M).sum(-1)
    det = aa * bb - ab * ab + 1e-12
    alpha, beta = (bb * am - ab * bm) / det, (aa * bm - ab * am) / det
    proj = np.clip(alpha[:, None] * A + beta[:, None] * B, 0.0, 1.0)
    q = ((np.interp(proj, lut, LEVELS) - im / 255.0) ** 2).sum(-1) * 255.0 ** 2
    return 2.0 * float(np.log1p(q / GAMMA_SCALE_LEVELS2).sum())


def _nelder_mead(f, x0, step, iters):
    """Minimise f from x0 (the simplex: x0 and x0 + step along each axis), standard
    coefficients (reflect 1, expand 2, contract 0.5, shrink 0.5), at most `iters` calls."""
    n = len(x0)
    pts = [np.asarray(x0, float)] + [x0 + step * e for e in np.eye(n)]
    val = [f(p) for p in pts]
    calls = n + 1
    while calls < iters:
        o = np.argsort(val)
        pts, val = [pts[i] for i in o], [val[i] for i in o]
        c = np.mean(pts[:-1], axis=0)
        r = c + (c - pts[-1])
        fr = f(r)
        calls += 1
        if fr < val[0]:
            e = c + 2.0 * (c - pts[-1])
            fe = f(e)
            calls += 1
            pts[-1], val[-1] = (e, fe) if fe < fr else (r, fr)
        elif fr < val[-2]:
            pts[-1], val[-1] = r, fr
        else:
            k = c + 0.5 * (pts[-1] - c)
            fk = f(k)
            calls += 1
            if fk < val[-1]:
                pts[-1], val[-1] = k, fk
            else:
                pts = [pts[0]] + [pts[0] + 0.5 * (p - pts[0]) for p in pts[1:]]
                val = [val[0]] + [f(p) for p in pts[1:]]
                calls += n
    i = int(np.argmin(val))
    return pts[i], val[i]


def checked_uint8(rgb):
    """rgb as an (H, W, 3) uint8 array, else one UserError: the decode is a table indexed
    by the camera's 8-bit levels."""
    a = np.asarray(rgb)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        raise UserError(f"the `{ESTIMATED_RESPONSE}` response reads one (H, W, 3) uint8 RGB image, "
                        f"got {a.shape} {a.dtype}")
    return a


def estimate_curve(rgb):
    """The camera's decode from one uint8 RGB image (responses.ESTIMATED_RESPONSE): the power
    law of estimate_gamma, then the bent family (curve_lut) fitted from it by the same
    edge-profile cost (curve_cost) plus Gaussian priors on gamma (GAMMA_PRIOR,
    GAMMA_PRIOR_SD) and on each bend knot (0, CURVE_PRIOR_SD). Returns (gamma, bend): bend
    None when the bent curve does not lower the cost by more than CURVE_GAIN (the image
    cannot tell, or the curve is a power law), so such an image decodes exactly as the power
    law did before the family existed."""
    rgb = checked_uint8(rgb)
    g0 = estimate_gamma(rgb)
    a, m, b = edge_profiles(rgb)
    if len(a) < GAMMA_MIN_PROFILES:
        return g0, None
    ia, im, ib = (np.rint(x * 255.0).astype(np.intp) for x in (a, m, b))

    def J(p):
        g, bend = p[0], p[1:]
        if not GAMMA_GRID[0] <= g <= GAMMA_GRID[-1]:
            return np.inf
        return (curve_cost(ia, im, ib, curve_lut(g, bend))
                + (g - GAMMA_PRIOR) ** 2 / (2.0 * GAMMA_PRIOR_SD ** 2)
                + float((bend ** 2).sum()) / (2.0 * CURVE_PRIOR_SD ** 2))
    x0 = np.concatenate([[g0], np.zeros(len(CURVE_KNOTS) - 1)])
    j0 = J(x0)
    x, j = _nelder_mead(J, x0, 0.25, CURVE_ITERS)
    if not j0 - j > CURVE_GAIN:
        return g0, None
    return float(x[0]), x[1:]


def estimated_linear(rgb):
    """An image of an unknown camera decoded to linear [0, 1] floats through estimate_curve's
    answer: the power law itself (responses.gamma_to_linear) when the bend was not kept."""
    rgb = checked_uint8(rgb)
    g, bend = estimate_curve(rgb)
    if bend is None:
        return gamma_to_linear(rgb, g)
    return curve_lut(g, bend)[rgb]


def linearised(rgb, response="linear"):
    """The image the colour and coverage model is fitted to: the camera's values decoded to
    linear intensity (common.RESPONSES[response].decode), in 8-bit units (0..255 float), so
    that the model's linear mixing of colours at an edge holds and the scales in levels
    (SCALE_FLOOR, MIN_CONTRAST) keep their meaning at the top of the range. With the
    `linear` response the image itself is returned, untouched: the MuJoCo regimes' fits are
    byte-identical to what they were before responses existed. The `estimate` response
    (responses.ESTIMATED_RESPONSE, an unknown camera) decodes through the power law whose gamma
    estimate_gamma reads from the image. The masks and the starts are always read from the
    camera's values (v1's thresholds are defined on them)."""
    if response == "linear":
        return rgb
    if response == ESTIMATED_RESPONSE:
        return 255.0 * estimated_linear(rgb)
    if response not in RESPONSES:
        raise UserError(f"unknown camera response {response!r} (choose from "
                        f"{', '.join(RESPONSE_NAMES)})")
    return 255.0 * RESPONSES[response].decode(rgb)
