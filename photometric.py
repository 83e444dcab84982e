"""Camera-style photometric ops on MuJoCo renders: `augment()` draws, per image, a shading
field, a soft shadow blob beside the cube, an exposure gain, a white balance, a blur, shot and
read noise, an sRGB or gamma tone curve and a JPEG round trip (the why, the sources and the
ranges' reasons: augment.py, whose analysis scores the nets trained with them); the `wide`
set adds a filmic S-curve with highlight desaturation and a whole-image desaturation. train.py
--augment camera|wide feeds its batches through them.
"""
import math

import numpy as np

import responses
from common import world_to_pixel

# name -> probability of the op on one image. The tone curve has three outcomes: linear (the
# MuJoCo look, kept for 1 - PROB so the net does not forget the training renderer), sRGB or
# a gamma, half each.
CAMERA = {
    "shading": 0.5,     # a real table is never evenly lit; the path tracer's area light falls off
    "blob": 0.5,        # soft shadows: MuJoCo's shadow map is hard or absent
    "exposure": 0.8,    # auto-exposure differs between renderers and cameras
    "white_balance": 0.5,
    "blur": 0.5,        # defocus / antialiasing filter differences
    "noise": 0.5,       # a path tracer's Monte-Carlo noise and a sensor's shot/read noise
    "tone": 0.7,        # THE failure mode: sRGB / gamma encoding of linear intensities
    "jpeg": 0.5,        # compression artefacts of a real camera stream
}
# The wide look: CAMERA plus two ops a path tracer's or a phone's pipeline has and MuJoCo's
# renders do not. Their draws are made only when one of them can fire, after all of CAMERA's,
# so CAMERA's stream (the tracked deploy_aug runs) is unchanged.
#   film        a filmic S-curve (toe and shoulder) with highlight desaturation, in place of
#               the sRGB / gamma tone curve on the images it fires on
#   desaturate  the whole image pulled toward its luminance, so that the cube's colour runs
#               from hard's saturated draws down to grey (a pale, grey or washed-out cube)
WIDE = {**CAMERA, "film": 0.4, "desaturate": 0.4}
OPS = tuple(WIDE)
NONE = {k: 0.0 for k in OPS}
AUGMENTS = {"": None, "camera": CAMERA, "wide": WIDE}

# ranges (and why)
EXPOSURE = (0.75, 1.3)        # log-uniform gain: +-1/3 stop, beyond it the cube clips
WB_GAIN = (0.9, 1.1)          # R and B gains relative to G: a mis-set white balance
GAMMA = (1.6, 2.6)            # encode with I^(1/gamma): the span of camera/display gammas
BLUR_SIGMA = (0.0, 1.2)       # px: a 128 px render is sharp; a real lens/AA filter is ~1 px
SHOT_A = (1e-4, 2e-3)         # log-uniform Poisson gain a (variance a*I, I in [0, 1])
READ_B = (0.0, 0.01)          # Gaussian read-noise std on [0, 1]
JPEG_Q = (50, 95)             # OpenCV JPEG quality, inclusive
FILM_SHOULDER = (1.5, 8.0)    # log-uniform exposure into the filmic curve: 1.5 barely bends,
                              # 8 compresses the top third of the range into a shoulder
FILM_GAMMA = (1.8, 2.4)       # the display encoding after the filmic curve
FILM_DESAT = (0.0, 1.0)       # highlight desaturation: share of the way to luminance at white
FILM_KNEE = (0.5, 0.8)        # ... starting at this encoded luminance
DESAT = (0.0, 1.0)            # desaturate: the saturation kept (0 = a grey image)
LUMA = responses.LUMA.astype(np.float32)   # Rec. 709 luminance weights
# Hable's filmic curve (the "Uncharted 2" operator): shoulder A, linear B, angle C, toe D, E, F;
# a well-known S-curve with a toe and a shoulder, used here only as one member of its class.
# Not responses.py's film family on purpose: that family draws the wild regime's images,
# which the nets are measured on; the augmentation is its own member of the class (Hable's
# fixed coefficients behind a drawn exposure and gamma, a linear highlight ramp), so a net
# is not scored on the very curves it was taught
HABLE = (0.15, 0.50, 0.10, 0.20, 0.02, 0.30)
SHADE_TILT = 0.2              # linear gradient amplitude across the image, up to +-20 %
SHADE_VIGNETTE = (-0.15, 0.05)  # quadratic radial term (negative = darker corners)
BLOB_DARK = (0.10, 0.40)      # fraction of light removed inside the blob
BLOB_RADIUS = (5.0, 12.0)     # px, flat core of the blob (the cube is ~22 px across)
BLOB_SOFT = (2.0, 5.0)        # px, Gaussian edge width
BLOB_DIST = (16.0, 28.0)      # px from the cube's projected centre to the blob's centre
BLOB_CLEAR = 3.0              # px: the blob (core + 3 edge widths) stays this far off the centre

_GRIDS = {}


def _grid(h, w):
    """Pixel-index coordinates u, v (h, w) and the normalised p_u, p_v in [-1, 1] and
    |p|^2 - 2/3 (its mean over the image is ~0), made once per image size."""
    if (h, w) not in _GRIDS:
        v, u = np.mgrid[0:h, 0:w].astype(np.float32)
        pu, pv = 2 * u / (w - 1) - 1, 2 * v / (h - 1) - 1
        _GRIDS[h, w] = (u, v, pu, pv, (pu ** 2 + pv ** 2 - 2 / 3).astype(np.float32))
    return _GRIDS[h, w]


def hable(x):
    """Hable's filmic curve on linear x >= 0 (unnormalised: hable(0) = 0, rising, bounded)."""
    a, b, c, d, e, f = HABLE
    return (x * (a * x + c * b) + d * e) / (x * (a * x + b) + d * f) - e / f


def film_encode(x, shoulder, gamma):
    """Linear [0, 1] -> encoded [0, 1] through a filmic S-curve: hable(shoulder x) normalised
    so 1 maps to 1, then the display power 1 / gamma. Monotone, 0 -> 0, 1 -> 1."""
    y = hable(np.asarray(x, np.float32) * np.float32(shoulder)) / np.float32(hable(shoulder))
    return np.power(np.maximum(y, 0), np.float32(1 / gamma))


def desaturate_highlights(e, amount, knee):
    """Encoded RGB rows (..., 3) in [0, 1]: pixels whose luminance passes `knee` pulled toward
    it, by `amount` at white (filmic pipelines desaturate what they compress)."""
    y = e @ LUMA
    t = np.clip((y - knee) / max(1 - knee, 1e-6), 0, 1)[..., None] * np.float32(amount)
    return e + t * (y[..., None] - e)


def _loguniform(rng, lo, hi, n):
    return np.exp(rng.uniform(math.log(lo), math.log(hi), n))


def blob_params(rng, n):
    """Per image: direction, distance, core radius, edge width, darkening. The radius is
    clipped so that the blob's reach (core + 3 edge widths) ends BLOB_CLEAR px short of the
    cube's centre: the darkening there is exactly 0."""
    theta = rng.uniform(0, 2 * np.pi, n)
    dist = rng.uniform(*BLOB_DIST, n)
    soft = rng.uniform(*BLOB_SOFT, n)
    radius = np.minimum(rng.uniform(*BLOB_RADIUS, n), dist - 3 * soft - BLOB_CLEAR)
    radius = np.maximum(radius, 0.0)
    soft = np.minimum(soft, (dist - BLOB_CLEAR) / 3)
    dark = rng.uniform(*BLOB_DARK, n)
    return theta, dist, radius, soft, dark


def shading_field(h, w, theta, tilt, vignette):
    """Multiplicative smooth field (h, w): 1 + tilt * (direction . p) + vignette * (|p|^2 - 2/3),
    p in [-1, 1]^2 over the image (2/3 is the mean of |p|^2, so the mean gain stays ~1)."""
    _, _, pu, pv, r2 = _grid(h, w)
    g = pu * np.float32(tilt * np.cos(theta))
    g += pv * np.float32(tilt * np.sin(theta))
    g += r2 * np.float32(vignette)
    g += np.float32(1)
    return g


_BANK = None
BANK_SIDE = 384            # px, side of the fixed bank of unit normals the noise is cut from


def _noise_bank():
    """A fixed (BANK_SIDE, BANK_SIDE, 3) array of unit normals, made once per process from a
    constant seed. An image's noise is a window of it at an offset (and a sign) drawn from
    the caller's rng: drawing 49 k fresh normals per image would cost more than the rest of
    augment() together, and a net cannot memorise 65 k windows of 440 k values."""
    global _BANK
    if _BANK is None:
        _BANK = np.random.default_rng(20240616).standard_normal((BANK_SIDE, BANK_SIDE, 3),
                                                                dtype=np.float32)
    return _BANK


def augment(images, rng, xy=None, probs=CAMERA):
    """(B, H, W, 3) uint8 -> augmented (B, H, W, 3) uint8, a new array. rng: a numpy
    Generator (the only source of randomness: same rng state, same output). xy: (B, 2) cube
    centres in metres (the labels), where the shadow blob is placed beside; without it the
    blob is skipped. probs: op name -> probability (CAMERA; NONE gives the input back)."""
    import cv2
    images = np.asarray(images)
    if images.dtype != np.uint8 or images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(f"augment wants (B, H, W, 3) uint8, got {images.shape} {images.dtype}")
    b, h, w, _ = images.shape
    p = {**NONE, **(probs or {})}
    unknown = set(p) - set(OPS)
    if unknown:
        raise ValueError(f"unknown augmentation op(s) {sorted(unknown)}: choose from {list(OPS)}")
    # every draw is made for every image, whether its op fires or not: an image's draws do
    # not depend on which ops fired, and changing one probability leaves the others' values
    on = {k: rng.random(b) < p[k] for k in CAMERA}
    on.update({k: np.zeros(b, bool) for k in OPS if k not in CAMERA})
    sh = (rng.uniform(0, 2 * np.pi, b), rng.uniform(0, SHADE_TILT, b),
          rng.uniform(*SHADE_VIGNETTE, b))
    bl = blob_params(rng, b)
    gain = _loguniform(rng, *EXPOSURE, b)
    wb = rng.uniform(*WB_GAIN, (b, 3))
    wb[:, 1] = 1.0
    sigma = rng.uniform(*BLUR_SIGMA, b)
    shot, read = _loguniform(rng, *SHOT_A, b), rng.uniform(*READ_B, b)
    use_srgb = rng.random(b) < 0.5                   # tone: sRGB, else gamma
    gamma = rng.uniform(*GAMMA, b)
    quality = rng.integers(JPEG_Q[0], JPEG_Q[1] + 1, b)
    bank = _noise_bank()
    n_off = rng.integers(0, BANK_SIDE - max(h, w) + 1, (b, 2))
    n_sign = np.where(rng.random(b) < 0.5, -1.0, 1.0)
    if any(p[k] > 0 for k in OPS if k not in CAMERA):
        # last, and only then: CAMERA's draws (and so its tracked runs' batches) stay as they were
        on.update({k: rng.random(b) < p[k] for k in OPS if k not in CAMERA})
        film = (_loguniform(rng, *FILM_SHOULDER, b), rng.uniform(*FILM_GAMMA, b),
                rng.uniform(*FILM_DESAT, b), rng.uniform(*FILM_KNEE, b))
        keep = rng.uniform(*DESAT, b)
    if xy is not None:
        cu, cv = world_to_pixel(*np.asarray(xy, np.float64)[:, :2].T, size=w)
    on["blob"] &= xy is not None

    out = images.copy()
    float_ops = ("shading", "blob", "exposure", "white_balance", "blur", "noise", "tone",
                 "film", "desaturate")
    for i in range(b):
        if not any(on[k][i] for k in float_ops):
            continue
        # the render's linear intensities, on the 0..255 scale
        # (h, w * 3) rows: numpy's broadcast over a last axis of 3 is ~10x slower
        x = images[i].reshape(h, w * 3).astype(np.float32)
        # illumination (linear, multiplicative) and the camera's per-channel gains, fused
        g = np.ones(3, np.float32)
        if on["exposure"][i]:
            g *= gain[i]
        if on["white_balance"][i]:
            g *= wb[i]
        if on["shading"][i] or on["blob"][i]:
            f = shading_field(h, w, sh[0][i], sh[1][i], sh[2][i]) if on["shading"][i] \
                else np.ones((h, w), np.float32)
            if on["blob"][i]:
                _apply_blob(f, cu[i], cv[i], *(a[i] for a in bl))
            x *= np.repeat(f, 3, axis=1) * np.tile(g, w)
        elif (g != 1).any():
            x *= np.tile(g, w)
        if on["desaturate"][i]:        # in linear light, where a colour's greyness is defined
            x3 = x.reshape(h, w, 3)
            y = (x3 @ LUMA)[..., None]
            x = (y + np.float32(keep[i]) * (x3 - y)).reshape(h, w * 3)
        # optics
        if on["blur"][i] and sigma[i] > 0.05:
            x = cv2.GaussianBlur(x.reshape(h, w, 3), (0, 0), sigmaX=float(sigma[i]),
                                 sigmaY=float(sigma[i]), borderType=cv2.BORDER_REFLECT
                                 ).reshape(h, w * 3)
        np.minimum(x, 255.0, out=x)                  # the sensor saturates
        # sensor: Poisson-Gaussian (normal approximation), std 255 sqrt(a I + b^2), I = x / 255
        if on["noise"][i]:
            oy, ox = n_off[i]
            std = np.sqrt(x * np.float32(255 * shot[i]) + np.float32((255 * read[i]) ** 2))
            x += std * (np.float32(n_sign[i]) * bank[oy:oy + h, ox:ox + w].reshape(h, w * 3))
            np.clip(x, 0, 255, out=x)
        # tone curve: a filmic one replaces sRGB / gamma where it fires
        if on["film"][i]:
            e = film_encode(x.reshape(h, w, 3) * np.float32(1 / 255), film[0][i], film[1][i])
            e = desaturate_highlights(e, film[2][i], film[3][i])
            x = (np.clip(e, 0, 1) * np.float32(255)).astype(np.float32).reshape(h, w * 3)
        elif on["tone"][i]:
            x *= np.float32(1 / 255)
            if use_srgb[i]:
                dark = x <= 0.0031308
                lin = x * np.float32(12.92 * 255) if dark.any() else None
                x = cv2.pow(x, 1 / 2.4)
                x *= np.float32(1.055 * 255)
                x -= np.float32(0.055 * 255)
                if lin is not None:
                    x[dark] = lin[dark]
            else:
                x = cv2.pow(x, float(1 / gamma[i]))
                x *= np.float32(255)
        out[i] = cv2.convertScaleAbs(x).reshape(h, w, 3)  # round, saturate to uint8
    # compression (OpenCV's codec takes BGR; the channel order matters for chroma subsampling)
    for i in np.flatnonzero(on["jpeg"]):
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(out[i], cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, int(quality[i])])
        out[i] = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    return out


def _apply_blob(field, cu, cv, theta, dist, radius, soft, dark):
    """Multiply field (h, w) in place by one blob, computed in its bounding box only."""
    h, w = field.shape
    bu, bv = cu + dist * np.cos(theta), cv + dist * np.sin(theta)
    reach = radius + 3 * soft
    u0, u1 = max(int(np.floor(bu - reach)), 0), min(int(np.ceil(bu + reach)) + 1, w)
    v0, v1 = max(int(np.floor(bv - reach)), 0), min(int(np.ceil(bv + reach)) + 1, h)
    if u0 >= u1 or v0 >= v1:
        return
    u, v = _grid(h, w)[:2]
    r = np.hypot(u[v0:v1, u0:u1] - bu, v[v0:v1, u0:u1] - bv) - radius
    edge = np.exp(-0.5 * (np.maximum(r, 0) / max(soft, 1e-6)) ** 2)
    edge[r > 3 * soft] = 0.0
    field[v0:v1, u0:u1] *= (1.0 - dark * edge).astype(np.float32)


def make_rng(seed):
    """The augmentation stream of a training run: its own stream, so the batch order (drawn
    from default_rng(seed)) is the same with and without augmentation."""
    return np.random.default_rng([seed, 7])
