"""The camera's tone response: how its pixel values relate to linear intensity.

A response is named (RESPONSES: "linear", "srgb"; a camera's CameraSpec.response and a
regime's Regime.response give a name) and has an encode (linear -> camera values) and a
decode (camera values -> linear). A pure power law (gamma_to_linear) is what v3 decodes
through when the curve is unknown (ESTIMATED_RESPONSE: a gamma estimated per image). Imports
nothing from the repo; common.py builds the networks' input decoding on it (to_nchw).
"""
import numpy as np

# sRGB (IEC 61966-2-1): linear x -> 12.92 x up to 0.0031308, else 1.055 x^(1/2.4) - 0.055; its
# inverse switches at 0.04045 = 12.92 * 0.0031308. The pbr regime's camera ends in this curve
# (render_pbr.expose); the MuJoCo regimes' pixels are the rasteriser's linear output.
SRGB_SLOPE, SRGB_EXPONENT, SRGB_OFFSET = 12.92, 2.4, 0.055
SRGB_THRESHOLD = 0.04045                       # encoded value where the two pieces meet
SRGB_LINEAR_THRESHOLD = SRGB_THRESHOLD / SRGB_SLOPE   # the same point in linear units


def _unit(v):
    """uint8 pixels -> floats in [0, 1]; floats are taken as they are (already in [0, 1])."""
    a = np.asarray(v)
    return a / 255.0 if a.dtype == np.uint8 else a.astype(np.float64)


def srgb_to_linear(v):
    """sRGB-encoded values (uint8 0..255, or floats in [0, 1]) -> linear floats in [0, 1]."""
    e = _unit(v)
    return np.where(e <= SRGB_THRESHOLD, e / SRGB_SLOPE,
                    ((np.maximum(e, SRGB_THRESHOLD) + SRGB_OFFSET) / (1 + SRGB_OFFSET)) ** SRGB_EXPONENT)


def linear_to_srgb(x):
    """Linear floats in [0, 1] (or uint8, read as /255) -> sRGB-encoded floats in [0, 1],
    not quantised (multiply by 255 and round for 8-bit pixels)."""
    x = _unit(x)
    return np.where(x <= SRGB_LINEAR_THRESHOLD, x * SRGB_SLOPE,
                    (1 + SRGB_OFFSET) * np.maximum(x, SRGB_LINEAR_THRESHOLD) ** (1 / SRGB_EXPONENT)
                    - SRGB_OFFSET)


def _identity(v):
    return _unit(v)


class Response(tuple):
    """A camera response by name: .encode (linear -> camera values) and .decode (camera
    values -> linear), both on floats in [0, 1] (uint8 input is read as /255)."""
    __slots__ = ()

    def __new__(cls, encode, decode):
        return super().__new__(cls, (encode, decode))

    encode = property(lambda self: self[0])
    decode = property(lambda self: self[1])


# select a camera response by name: RESPONSES["srgb"].decode(img) linearises an sRGB image
RESPONSES = {"linear": Response(_identity, _identity),
             "srgb": Response(linear_to_srgb, srgb_to_linear)}


def gamma_to_linear(v, gamma):
    """A pure power-law response's decode: camera values (uint8, or floats in [0, 1]) ->
    linear floats v^gamma (gamma 1 = linear; ~2.2 is close to sRGB away from the black end)."""
    return np.maximum(_unit(v), 0.0) ** gamma


def linear_to_gamma(x, gamma):
    """The power law's encode: linear floats in [0, 1] (or uint8, read as /255) -> x^(1/gamma)."""
    return np.maximum(_unit(x), 0.0) ** (1.0 / gamma)


# A response no fixed curve describes: the camera is unknown, and v3 estimates a power law's
# gamma from each image itself (baseline_v3.estimate_gamma) before decoding through it. It is
# a name a camera (CameraSpec.response, Regime.response) may give, not a RESPONSES entry: it
# has no encode, and its decode depends on the image.
ESTIMATED_RESPONSE = "estimate"
RESPONSE_NAMES = (*RESPONSES, ESTIMATED_RESPONSE)


# --- CIELAB, for colour contrast stated as a Delta E --------------------------------------------
# sRGB's primaries and D65 white (IEC 61966-2-1): linear RGB -> CIE XYZ, and the D65 white
# point the Lab conversion normalises by (CIE 15, Y = 1). The one sRGB -> Lab conversion of the
# repo: the wild regime's colour draws state their cube/table contrast with it.
SRGB_TO_XYZ = np.array([[0.4124564, 0.3575761, 0.1804375],
                        [0.2126729, 0.7151522, 0.0721750],
                        [0.0193339, 0.1191920, 0.9503041]])
D65_WHITE = SRGB_TO_XYZ.sum(axis=1)            # XYZ of linear RGB (1, 1, 1)
LAB_EPSILON, LAB_KAPPA = 216 / 24389, 24389 / 27   # CIE's exact constants (the cube-root knee)


def srgb_to_lab(rgb):
    """sRGB display colours (..., 3), floats in [0, 1] or uint8 -> CIELAB (..., 3), D65."""
    xyz = srgb_to_linear(rgb) @ SRGB_TO_XYZ.T / D65_WHITE
    f = np.where(xyz > LAB_EPSILON, np.cbrt(np.maximum(xyz, LAB_EPSILON)),
                 (LAB_KAPPA * xyz + 16) / 116)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]),
                     200 * (f[..., 1] - f[..., 2])], axis=-1)


def delta_e76(rgb1, rgb2):
    """CIE76 colour difference (Euclidean distance in CIELAB) of two sRGB display colours."""
    return np.linalg.norm(srgb_to_lab(rgb1) - srgb_to_lab(rgb2), axis=-1)


# --- film curves: the wild regime's camera responses, drawn per image ----------------------------
# Each curve is an encode (linear in [0, 1] -> display value in [0, 1]), monotone, with 0 -> 0
# and 1 -> 1 (tests/test_wild.py checks both). The family covers:
#   * "srgb": the sRGB curve itself (what pbr's camera ends in);
#   * "gamma": a pure power law x^(1/g) (what `estimate` models), g drawn in FILM_GAMMA;
#   * "hable": Hable's filmic curve (the Uncharted 2 operator) -- a toe that crushes the
#     blacks and a shoulder that rolls off the highlights -- on x scaled to a drawn white point,
#     normalised so 1 -> 1, then a 2.2 display gamma, as the operator is used;
#   * "aces": Narkowicz's fit of the ACES reference rendering transform (an S curve with a
#     steep mid-tone and a long shoulder) on x times a drawn pre-exposure, normalised so
#     1 -> 1, then the sRGB curve.
# None of the S curves is a power law, so a fitted gamma is only an approximation of them.
# Their ranges: Hable's shoulder strength A and toe strength D are drawn around his published
# A 0.15, D 0.20 (the other four of his constants are fixed at his values: with C <= 1 and
# C F >= E the curve is monotone for x >= 0, see hable()); the white point (the linear
# input, in units of the clip level, that maps to white) spans a mild shoulder (2) to a strong
# one (8); ACES's pre-exposure spans Narkowicz's own 0.6 to 2. The camera's auto exposure
# puts the brightest 1 % of pixels at 0.8 of the clip level (render_pbr.expose), so a larger
# white point or pre-exposure washes a bright table out to white: the tops were lowered from
# Hable's 11.2 and 4 after looking at the first six wild train images.
FILM_GAMMA = (1.8, 2.6)
HABLE_A = (0.10, 0.30)                      # shoulder strength
HABLE_D = (0.10, 0.40)                      # toe strength
HABLE_WHITE = (2.0, 8.0)                    # linear input mapped to display white
HABLE_B, HABLE_C, HABLE_E, HABLE_F = 0.50, 0.10, 0.02, 0.30
HABLE_DISPLAY_GAMMA = 2.2
ACES_FIT = (2.51, 0.03, 2.43, 0.59, 0.14)   # Narkowicz 2015: x (a x + b) / (x (c x + d) + e)
ACES_EXPOSURE = (0.6, 2.0)
# highlight desaturation: above a knee of luminance, pixels are pulled toward their
# luminance (as a filmic pipeline's shoulder bleaches bright colours toward white)
DESAT_PROB = 0.5
DESAT_KNEE = (0.3, 0.8)                     # linear luminance where the pull starts
DESAT_STRENGTH = (0.3, 1.0)                 # share of the chroma removed at luminance 1
LUMA = SRGB_TO_XYZ[1]                       # Rec. 709 / sRGB luminance weights


def hable(x, a=0.15, d=0.20, white=11.2):
    """Hable's filmic curve on linear x (floats), normalised so 1 -> 1 and 0 -> 0, then the
    2.2 display gamma. The raw operator h(u) = (u (A u + C B) + D E) / (u (A u + B) + D F) - E/F
    has h(0) = 0 and a derivative whose numerator is A B (1 - C) u^2 + 2 A D (F - E) u
    + B D (C F - E): positive for u >= 0 with the fixed B, C, E, F, so it is monotone."""
    B, C, E, F = HABLE_B, HABLE_C, HABLE_E, HABLE_F

    def h(u):
        return (u * (a * u + C * B) + d * E) / (u * (a * u + B) + d * F) - E / F
    u = np.clip(np.asarray(x, np.float64), 0.0, 1.0) * white
    return (h(u) / h(white)) ** (1.0 / HABLE_DISPLAY_GAMMA)


def aces(x, exposure=1.0):
    """Narkowicz's ACES fit on linear x times `exposure`, normalised so 1 -> 1, then the
    sRGB curve. Its derivative's numerator (a d - b c) u^2 + 2 a e u + b e is positive for
    u >= 0 with the published constants, so it is monotone."""
    a, b, c, d, e = ACES_FIT

    def f(u):
        return u * (a * u + b) / (u * (c * u + d) + e)
    u = np.clip(np.asarray(x, np.float64), 0.0, 1.0) * exposure
    return linear_to_srgb(np.clip(f(u) / f(exposure), 0.0, 1.0))


def _gamma_curve(x, gamma=2.2):
    return np.clip(np.asarray(x, np.float64), 0.0, 1.0) ** (1.0 / gamma)


def _srgb_curve(x):
    return linear_to_srgb(np.clip(np.asarray(x, np.float64), 0.0, 1.0))


# kind -> (encode(x, **params), its drawn parameters: name -> (lo, hi) uniform)
FILM_CURVES = {"srgb": (_srgb_curve, {}),
               "gamma": (_gamma_curve, {"gamma": FILM_GAMMA}),
               "hable": (hable, {"a": HABLE_A, "d": HABLE_D, "white": HABLE_WHITE}),
               "aces": (aces, {"exposure": ACES_EXPOSURE})}
FILM_KINDS = tuple(FILM_CURVES)
FILM_PARAMS = tuple(f"{k}_{p}" for k, (_, ps) in FILM_CURVES.items() for p in ps)


def sample_film_curve(rng):
    """One image's film curve: {"kind", "<kind>_<param>": value for every curve's parameters
    (NaN for the kinds not drawn), "desat_knee", "desat_strength" (0 = none)}. A fixed count
    of draws whatever the kind (kind, every parameter, desaturation on/off, knee, strength),
    so the draws after it do not depend on it."""
    kind = FILM_KINDS[int(rng.integers(len(FILM_KINDS)))]
    out = {"kind": kind}
    for k, (_, ps) in FILM_CURVES.items():
        for p, (lo, hi) in ps.items():
            v = float(rng.uniform(lo, hi))
            out[f"{k}_{p}"] = v if k == kind else float("nan")
    desat = bool(rng.random() < DESAT_PROB)
    knee, strength = float(rng.uniform(*DESAT_KNEE)), float(rng.uniform(*DESAT_STRENGTH))
    out["desat_knee"] = knee if desat else float("nan")
    out["desat_strength"] = strength if desat else 0.0
    return out


def desaturate_highlights(x, knee, strength):
    """Linear RGB (..., 3) -> the same with bright pixels pulled toward their luminance Y:
    by strength * t^2, t = (Y - knee) / (1 - knee) clipped to [0, 1] (smooth at the knee, the
    full strength at Y = 1). Pixels darker than the knee are unchanged; luminance is kept."""
    x = np.asarray(x, np.float64)
    if strength <= 0:
        return x
    y = x @ LUMA
    t = np.clip((y - knee) / max(1.0 - knee, 1e-9), 0.0, 1.0)
    w = (strength * t * t)[..., None]
    return x + w * (y[..., None] - x)


def film_encode(x, curve):
    """Linear RGB in [0, 1] -> display values in [0, 1] through a drawn film curve
    (sample_film_curve): highlight desaturation, then the curve on each channel."""
    x = np.clip(np.asarray(x, np.float64), 0.0, 1.0)
    if curve.get("desat_strength", 0.0) > 0:
        x = np.clip(desaturate_highlights(x, curve["desat_knee"], curve["desat_strength"]), 0.0, 1.0)
    fn, ps = FILM_CURVES[curve["kind"]]
    return fn(x, **{p: curve[f"{curve['kind']}_{p}"] for p in ps})
