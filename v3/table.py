"""The table as a smooth colour field, and the cube as what does not fit it: candidates that
need no saturation and no chroma (a grey, white, black or dark cube, or one a film curve
desaturated), for detect_full's last candidate source (docs/v3.md, "Candidates from
contrast").

The table fills most of the frame, so it is fitted to the whole image with the cube's pixels
as outliers: in CIELAB (the colours read as sRGB, so a distance is CIE76 Delta E), block
medians, then a robust low-order polynomial per channel (table_field). A pixel is off the
table where its Delta E from the field is at least CONTRAST_MIN_DE, or TEXTURE_K times the
table's own local variation there when that is larger (a checker, a grain, a wood-like
texture varies about the field; a plain table's only variation is noise). The constants
were chosen on train images only (any-colour dev renders of field train's draws, wild
train, and hard, field and pbr train; docs/v3.md, "What was chosen on what").
"""
import cv2
import numpy as np

from common import UserError

BLOCK_PX = 8                  # the field is fitted to block medians: a block the cube covers
                              # less than half of keeps the table's colour
POLY_DEGREE = 2               # the field: a quadratic in u, v per channel (a point light's
                              # fall-off and a tint's gradient across 128 px are this smooth)
ROBUST_ITERS = 6              # re-weightings of the field's fit
ROBUST_C_DE = 4.0             # Cauchy scale of a block's residual (Delta E) in the re-weighting:
                              # the block medians of a plain table lie within ~2 of a quadratic
SMOOTH_PX = 1.0               # Gaussian sigma before the comparison: averages sensor noise and
                              # one-texel grain, not the cube's ~20 px body
CONTRAST_MIN_DE = 10.0        # off the table at this Delta E or more (a cube 15 from its table
                              # keeps the margin after blur and shading of its walls); 8, 10, 12
                              # on the any-colour dev renders (300): 98.3, 98.0, 97.3 % within
                              # 5 mm; 10 kept for its margin over a textured table
TEXTURE_K = 2.5               # ... or this many times the table's local variation, if larger
                              # (2, 2.5, 3 there: 98.0, 98.0, 97.0 %)
LOCAL_PX = 41                 # the window of the local variation (a median of the residual:
                              # the cube covers well under half of it)
SHADE_FREE = True             # a second mask that ignores pure darkening (a shadow): its blob
                              # holds a pale or coloured cube without the shadow it casts (the
                              # full mask again at twice the threshold, for a cube darker than
                              # its shadow, changed nothing on wild train's first 300: not kept)


def checked_rgb(rgb):
    """rgb as an (H, W, 3) uint8 array large enough for the field (two blocks a side), else
    one UserError."""
    a = np.asarray(rgb)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3 or min(a.shape[:2]) < 2 * BLOCK_PX:
        raise UserError(f"the table model takes one (H, W, 3) uint8 RGB image of at least "
                        f"{2 * BLOCK_PX} px a side, got {a.shape} {a.dtype}")
    return a


def to_lab(rgb):
    """uint8 RGB (read as sRGB) -> float32 CIELAB (L 0-100): OpenCV's float conversion, which
    decodes the sRGB curve first, so a distance between two pixels is their CIE76 Delta E."""
    return cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)


def _design(u, v, degree=POLY_DEGREE):
    """The polynomial's terms u^i v^j, i + j <= degree, at normalised coordinates."""
    return np.stack([u ** i * v ** j for i in range(degree + 1) for j in range(degree + 1 - i)],
                    axis=-1)


def table_field(lab):
    """The table's smooth colour field (H, W, 3) in CIELAB: block medians (BLOCK_PX), then a
    polynomial per channel (POLY_DEGREE) fitted by least squares re-weighted by a Cauchy
    weight of each block's Delta E residual (ROBUST_C_DE), so that the blocks the cube, its
    shadow or a distractor cover stop pulling it."""
    h, w = lab.shape[:2]
    nb_v, nb_u = h // BLOCK_PX, w // BLOCK_PX
    blocks = lab[:nb_v * BLOCK_PX, :nb_u * BLOCK_PX].reshape(nb_v, BLOCK_PX, nb_u, BLOCK_PX, 3)
    med = np.median(blocks.transpose(0, 2, 1, 3, 4).reshape(nb_v * nb_u, -1, 3), axis=1)
    vc, uc = np.mgrid[0:nb_v, 0:nb_u]
    scale_u, scale_v = 2.0 / w, 2.0 / h        # pixel centre -> [-1, 1]
    X = _design((uc.ravel() + 0.5) * BLOCK_PX * scale_u - 1.0,
                (vc.ravel() + 0.5) * BLOCK_PX * scale_v - 1.0).astype(np.float64)
    y = med.astype(np.float64)
    wgt = np.ones(len(y))
    for _ in range(ROBUST_ITERS):
        sw = np.sqrt(wgt)[:, None]
        coef = np.linalg.lstsq(X * sw, y * sw, rcond=None)[0]
        r = np.linalg.norm(X @ coef - y, axis=1)
        wgt = 1.0 / (1.0 + (r / ROBUST_C_DE) ** 2)
    vv, uu = np.mgrid[0:h, 0:w]
    Xf = _design((uu + 0.5) * scale_u - 1.0, (vv + 0.5) * scale_v - 1.0)
    return (Xf @ coef).astype(np.float32)


def contrast_maps(rgb):
    """(Delta E from the table field, the same without pure darkening, the threshold map):
    three (H, W) float32 arrays. The threshold is CONTRAST_MIN_DE or TEXTURE_K times the
    local median (LOCAL_PX window) of the Delta E map, whichever is larger."""
    lab = to_lab(checked_rgb(rgb))
    field = table_field(lab)
    d = cv2.GaussianBlur(lab, (0, 0), SMOOTH_PX) - field
    de = np.sqrt((d * d).sum(-1))
    lighter = np.maximum(d[..., 0], 0.0)         # a shadow only lowers L
    de_shade_free = np.sqrt(lighter * lighter + d[..., 1] ** 2 + d[..., 2] ** 2)
    local = cv2.medianBlur(np.clip(np.rint(de), 0, 255).astype(np.uint8), LOCAL_PX)
    thr = np.maximum(CONTRAST_MIN_DE, TEXTURE_K * local.astype(np.float32))
    return de, de_shade_free, thr


def contrast_masks(rgb):
    """The masks of what does not fit the table, as uint8 {0, 255}: the full Delta E mask,
    and (SHADE_FREE) the one that ignores pure darkening, for a cube beside its own shadow."""
    de, de_sf, thr = contrast_maps(rgb)
    out = [(de >= thr).astype(np.uint8) * 255]
    if SHADE_FREE:
        out.append((de_sf >= thr).astype(np.uint8) * 255)
    return out
