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
