"""The camera response: the image v3's colour model is fitted to, the camera's values decoded
to linear intensity (linearised), and for a camera whose curve nobody gives
(responses.ESTIMATED_RESPONSE) a power law's gamma read from each image's edge pixels
(estimate_gamma; docs/v3.md, "An unknown camera"). The prior's width was chosen on pbr and
hard train (python analyses/gamma_check.py; docs/v3.md, "An unknown camera").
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
GAMMA_PRIOR_SD = 0.5          # this wide (chosen on pbr train, docs/v3.md); it decides only
                              # where the image cannot: a cube colour with two equal channels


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
        return 255.0 * gamma_to_linear(rgb, estimate_gamma(rgb))
    if response not in RESPONSES:
        raise UserError(f"unknown camera response {response!r} (choose from "
                        f"{', '.join(RESPONSE_NAMES)})")
    return 255.0 * RESPONSES[response].decode(rgb)
