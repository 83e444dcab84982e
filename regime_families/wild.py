"""The wild regime family's records: its effect ranges, its per-image draws and its side-file
columns (regimes.REGISTRY["wild"] holds a WildEffects; regimes.draw_image calls draw_wild,
regimes.params_columns wild_columns; render_pbr.WildScene renders it). Kept out of regimes.py
for its length; imports only numpy and responses.py (the CIELAB contrast, the film curves),
so regimes.py stays at the bottom of the import graph.
"""
import math
from dataclasses import dataclass

import numpy as np

from responses import FILM_KINDS, FILM_PARAMS, delta_e76, sample_film_curve

# the wild regime's least colour difference between cube and table: CIE76 Delta E in CIELAB of
# the sRGB display colours (responses.delta_e76); ~2.3 is a just-noticeable difference and 15
# a plain one to the eye, so every wild cube is visible, however close in colour
WILD_MIN_DELTA_E = 15.0
WILD_RANGES = {
    "hue": (0.0, 1.0), "saturation": (0.0, 1.0), "value": (0.1, 1.0),    # any cube colour
    "table grey": (0.1, 0.9),                                            # dark to bright tables
}
WILD_TABLE_KINDS = ("plain", "noise", "wood")
WILD_LIGHT_KINDS = ("area", "sun")


@dataclass(frozen=True)
class WildEffects:
    """The wild regime: a harder Mitsuba 3 look (render_pbr.WildScene, on the pbr scene) for
    measuring on. Pose, then wild_appearance (any cube colour at least WILD_MIN_DELTA_E from a
    grey table, hard's light), then these, in this order (draw_wild). Ranges are (lo, hi) of
    uniform draws unless said otherwise. The ranges are the spec's (what a user's camera and
    room may show), not chosen on any split; spp was measured on train images (spp below)."""
    # light: pbr's square area light at hard's light position, or a sun
    sun_prob: float = 0.5                      # share of the images lit by a sun
    light_side_m: tuple = (0.05, 0.40)         # the area light's side (pbr's)
    sun_diameter_deg: tuple = (1.0, 12.0)      # the sun's angular diameter: sharp to soft shadows
    sun_elevation_deg: tuple = (20.0, 85.0)    # low (long shadows, grazing light) to high
    sun_azimuth_deg: tuple = (0.0, 360.0)
    sun_distance_m: float = 50.0               # the sun disc's distance (>> the 0.8 m table):
                                               # its radiance is set from its solid angle
    sky: tuple = (0.05, 0.5)                   # uniform environment radiance (both lights)
    # the cube
    alpha: tuple = (0.003, 0.4)                # GGX roughness, LOG-uniform: near-mirror to matte-ish
    bevel_m: tuple = (0.0, 0.0015)             # edge radius (pbr's)
    # the table: WILD_TABLE_KINDS with equal probability
    texture_contrast: tuple = (0.03, 0.12)     # smooth noise (pbr's): Michelson contrast
    texture_scale_m: tuple = (0.003, 0.015)    # ... its correlation length
    wood_contrast: tuple = (0.05, 0.3)         # wood grain: Michelson contrast (mean channel)
    wood_period_m: tuple = (0.005, 0.02)       # ring spacing (the texture's texel is 1.56 mm)
    wood_centre_m: tuple = (0.3, 3.0)          # ring centre's distance from the table centre:
                                               # curved rings to near-straight stripes
    wood_angle: tuple = (0.0, 2 * math.pi)     # direction of the ring centre
    wood_warp: float = 0.8                     # ring distortion, in ring periods, by a smooth
    wood_warp_scale_m: float = 0.03            # noise of this correlation length
    wood_tint: tuple = (0.8, 1.0, 1.3)         # per-channel depth of the dark rings: browner
    # the camera, in this order on the linear render
    exposure: tuple = (0.6, 1.4)               # times the automatic exposure (pbr's auto one)
    white_balance: tuple = (0.85, 1.15)        # per-channel gain, drawn per channel
    vignette: tuple = (0.0, 0.35)              # gain loss at the image corners, quadratic in r
    noise_gain: tuple = (4.0, 40.0)            # sensor noise (field's): variance I/g + read^2,
    read_noise: tuple = (0.0, 4.0)             # 8-bit-scaled linear units, before the curve
    # then a film curve (responses.sample_film_curve: the kinds, desaturation), rounding to uint8
    jpeg_prob: float = 0.5
    jpeg_quality: tuple = (50, 95)             # inclusive
    # the renderer (render_pbr.PbrScene's fields, same meaning)
    auto_percentile: float = 99.0
    auto_level: float = 0.8
    light_irradiance_1m: float = 2 * math.pi   # pbr's; the sun's irradiance (normal to it) is
                                               # this times light_diffuse, as if 1 m away
    spp: int = 64                              # samples per pixel (stratified: a square): the
                                               # lowest whose path-tracing noise is below the
                                               # sensor noise's, medians over wild train images
                                               # 0-9 (8-bit linear RMS vs a 1024-spp render, at
                                               # max_depth 2): 16 spp 3.13 > 3.07, 64 spp 1.59
    rfilter: str = "gaussian"
    max_depth: int = 2                         # direct light only (the area light or sun, and
                                               # the sky): with near-mirror coats, pbr's 5 lets
                                               # table -> cube -> light caustic paths through as
                                               # fireflies that 64 spp does not average out
                                               # (on wild train images 1, 3, 9, 10: largest
                                               # deviation from a 1024-spp render 73-343 8-bit
                                               # levels at depth 5, 14-32 at depth 2); the
                                               # cost is the cube's colour bleeding onto the table
    matte: bool = False
    variant: str = "llvm_ad_rgb"
    threads: int = 1


def draw_wild(rng, fx, cube_rgba, table_rgba):
    """The wild regime's draws after pose and appearance (WildEffects, in its order): a fixed
    count of draws on every image, the unused ones recorded as NaN (or 0: no vignette, no
    JPEG), so the order is the data. `seed` seeds Mitsuba's sampler; the table noise comes
    from <image key> + [PBR_NOISE_TAG], the wood warp from + [WILD_GRAIN_TAG], the sensor
    noise from + [NOISE_TAG]. delta_e: the cube/table colour difference (not a draw)."""
    light = WILD_LIGHT_KINDS[int(rng.random() < fx.sun_prob)]
    side = float(rng.uniform(*fx.light_side_m))
    diam = float(rng.uniform(*fx.sun_diameter_deg))
    elev = float(rng.uniform(*fx.sun_elevation_deg))
    azim = float(rng.uniform(*fx.sun_azimuth_deg))
    sky = float(rng.uniform(*fx.sky))
    alpha = float(math.exp(rng.uniform(math.log(fx.alpha[0]), math.log(fx.alpha[1]))))
    bevel = float(rng.uniform(*fx.bevel_m))
    table = WILD_TABLE_KINDS[int(rng.integers(len(WILD_TABLE_KINDS)))]
    n_contrast = float(rng.uniform(*fx.texture_contrast))
    n_scale = float(rng.uniform(*fx.texture_scale_m))
    w_contrast = float(rng.uniform(*fx.wood_contrast))
    w_period = float(rng.uniform(*fx.wood_period_m))
    w_centre = float(rng.uniform(*fx.wood_centre_m))
    w_angle = float(rng.uniform(*fx.wood_angle))
    exposure = float(rng.uniform(*fx.exposure))
    wb = tuple(float(w) for w in rng.uniform(*fx.white_balance, size=3))
    vignette = float(rng.uniform(*fx.vignette))
    gain = float(rng.uniform(*fx.noise_gain))
    read = float(rng.uniform(*fx.read_noise))
    curve = sample_film_curve(rng)
    jpeg = bool(rng.random() < fx.jpeg_prob)
    q = int(rng.integers(fx.jpeg_quality[0], fx.jpeg_quality[1] + 1))
    seed = int(rng.integers(0, 2 ** 32))
    nan = float("nan")
    if light == "area":
        diam = elev = azim = nan
    else:
        side = nan
    if table != "noise":
        n_contrast = n_scale = nan
    if table != "wood":
        w_contrast = w_period = w_centre = w_angle = nan
    return {"light_kind": light, "light_side_m": side, "sun_diameter_deg": diam,
            "sun_elevation_deg": elev, "sun_azimuth_deg": azim, "sky": sky,
            "alpha": nan if fx.matte else alpha, "bevel_m": bevel, "table_kind": table,
            "texture_contrast": n_contrast, "texture_scale_m": n_scale,
            "wood_contrast": w_contrast, "wood_period_m": w_period, "wood_centre_m": w_centre,
            "wood_angle": w_angle, "exposure": exposure, "wb": wb, "vignette": vignette,
            "noise_gain": gain, "read_noise": read, "curve": curve,
            "jpeg_quality": q if jpeg else 0, "seed": seed,
            "delta_e": float(delta_e76(np.array(cube_rgba[:3]), np.array(table_rgba[:3])))}


# the wild side-file columns (each wild_<name>): scalars of draw_wild, then the kinds as indices
WILD_COLUMNS = ("light_side_m", "sun_diameter_deg", "sun_elevation_deg", "sun_azimuth_deg", "sky",
                "alpha", "bevel_m", "texture_contrast", "texture_scale_m", "wood_contrast",
                "wood_period_m", "wood_centre_m", "wood_angle", "exposure", "vignette",
                "noise_gain", "read_noise", "delta_e")


def wild_columns(draws):
    """The wild_* side-file columns of a list of wild draws (draw_image with a "wild" entry)."""
    w = [d["wild"] for d in draws]
    col = {"wild_" + k: np.array([x[k] for x in w], np.float64) for k in WILD_COLUMNS}
    col["wild_white_balance"] = np.array([x["wb"] for x in w], np.float64).reshape(len(w), 3)
    col["wild_light_kind"] = np.array([WILD_LIGHT_KINDS.index(x["light_kind"]) for x in w], np.int8)
    col["wild_table_kind"] = np.array([WILD_TABLE_KINDS.index(x["table_kind"]) for x in w], np.int8)
    col["wild_curve_kind"] = np.array([FILM_KINDS.index(x["curve"]["kind"]) for x in w], np.int8)
    for k in (*FILM_PARAMS, "desat_knee", "desat_strength"):
        col["wild_curve_" + k] = np.array([x["curve"][k] for x in w], np.float64)
    col["wild_jpeg_quality"] = np.array([x["jpeg_quality"] for x in w], np.int16)
    col["wild_seed"] = np.array([x["seed"] for x in w], np.uint32)
    col["wild_light_kinds"] = np.array(WILD_LIGHT_KINDS)
    col["wild_table_kinds"] = np.array(WILD_TABLE_KINDS)
    col["wild_curve_kinds"] = np.array(FILM_KINDS)
    # measured by the renderer, not drawn (linear = decoded pixel / (auto_gain * exposure ...))
    col["wild_auto_gain"] = np.array([d.get("auto_gain", np.nan) for d in draws], np.float64)
    return col
