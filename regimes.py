"""The regime registry: every dataset regime is one record here, and nothing else names one.

A regime is: a fixed seed-stream id, an appearance sampler, optional render-side effects (a
scene change drawn per image: shadows, table texture, distractors), optional image-side
effects (a camera model applied to the render), and its default split sizes. gen_dataset.py
renders whatever a record says, common.REGIMES is the tuple of the names in registry order,
and common.load_split accepts them. Adding a regime = adding a record to REGISTRY (and, if
it needs a new appearance sampler, that function beside it); nothing else changes.

The pbr regime (a second renderer) is drawn by Mitsuba 3 instead of MuJoCo: its record carries a
PbrEffects (Regime.pbr), gen_dataset.make_scene hands it to render_pbr.PbrScene, and its
side file gains pbr_* columns (params_columns; the other regimes' files keep theirs). The
wild regime is Mitsuba too, with a harder look to measure on: its Regime.pbr is a
WildEffects (any cube colour at least WILD_MIN_DELTA_E from the table, area light or sun,
near-mirror gloss, wood tables, a drawn camera and film curve), rendered by
render_pbr.WildScene, its side file gaining wild_* columns instead. Every path that asks
`reg.pbr is not None` (a Mitsuba regime) takes both; MITSUBA_EFFECTS names the two records.

VARIANTS are the columns of the robustness table: hard val, with its exact
poses and appearance (the same seed stream, so the same images), plus exactly one effect at
a fixed severity. `python gen_dataset.py --variant all` builds them into data/robust/<name>/,
and a scorer loops over ROBUSTNESS_COLUMNS with common.load_split(name, "val").

Seed streams (numpy SeedSequence entropy lists; split = index in SPLITS):
  * sequential regimes (easy id 0, hard id 1): one stream per split, [seed, id, split], drawn
    image after image -- exactly the pre-registry generator, so their data stay byte-identical;
  * per-image regimes (field id 2, pbr id 3, wild id 4): image i draws pose, appearance and effects from
    [seed, id, split, i], so any worker can render any image and a serial run equals a
    parallel one, and a single image can be re-drawn to trace a failure;
  * a variant draws its effect parameters from [seed, base id, split, i, FX_TAG]; camera noise
    comes from <image key> + [NOISE_TAG] and the grain texture from <image key> + [GRAIN_TAG]
    (image key = [seed, id, split, i]), so neither shifts any other draw; pbr's table noise
    comes from <image key> + [PBR_NOISE_TAG], and its Mitsuba sampler seed is a draw; wild's
    table noise and sensor noise use the same tags on its own keys, its wood grain's warp
    <image key> + [WILD_GRAIN_TAG].
  SeedSequence pads entropy shorter than 4 words with zeros, so [s, id, split] and
  [s, id, split, 0] are the same stream: that is why every extra stream carries a non-zero
  5th word, and why field's image 0 shares the (unused) split stream [s, 2, split].

Reads and writes nothing; imports only numpy (cv2 inside the camera step) and, from the repo,
responses.py (which imports nothing from it: the wild regime's colour contrast is its CIELAB
Delta E, its film curves responses'): with it the bottom of the import graph (common.py
imports it to build REGIMES). Its
own data live here (SPLITS, the easy regime's fixed appearance, UserError) and common.py
re-exports them; the scene geometry a draw needs (XY_RANGE, CUBE_HALF, TABLE_HALF) is handed
in by the caller as a Geometry record, common.GEOMETRY.
"""
import math
from dataclasses import asdict, dataclass
from typing import Callable, Optional

import numpy as np

from regime_families.wild import (WILD_COLUMNS, WILD_LIGHT_KINDS, WILD_MIN_DELTA_E,  # noqa: F401
                                  WILD_RANGES, WILD_TABLE_KINDS, WildEffects, draw_wild,
                                  wild_columns)
from responses import delta_e76

FX_TAG, NOISE_TAG, GRAIN_TAG = 1, 2, 3     # 5th words of the extra per-image streams
PBR_NOISE_TAG = 4                          # ... and of the pbr table-noise stream
WILD_GRAIN_TAG = 5                         # ... and of the wild wood grain's warp field
TEXTURE_KINDS = ("plain", "checker", "grain")
DISTRACTOR_TYPES = ("sphere", "cylinder", "disc", "mat", "capsule")
MAX_DISTRACTORS = 4                        # columns in the side file, slots in the scene
TEX_SIZE = 512                             # texels across the whole 0.8 m table: 1.56 mm each
GRAIN_TEXELS = 2                           # grain dot = 2 x 2 texels = 3.1 mm ~ one pixel
CLEARANCE_M = 0.005                        # distractor footprint to cube circumscribed circle

SPLITS = ("train", "val")                  # a split's index is its seed-stream word

# --- the easy regime's fixed appearance (the original project's values) ------------------------
EASY_CUBE_RGBA = (0.80, 0.15, 0.15, 1.0)
EASY_TABLE_RGBA = (0.75, 0.75, 0.72, 1.0)
EASY_LIGHT_POS = (0.0, 0.0, 1.2)
EASY_LIGHT_DIFFUSE = 0.7


class UserError(Exception):
    """A problem the user can fix (missing data, bad input). Printed as one line, exit 2.
    Defined here, at the bottom of the import graph, so that this module imports nothing from
    the repo; common.UserError is this class (every script imports it from common)."""


class ResponseRefused(UserError):
    """A network that decodes a known camera curve, asked to take an unknown one (common.
    network_response): a table records the cell as refused, where any other UserError fails."""


@dataclass(frozen=True)
class Geometry:
    """The scene geometry a draw needs, handed in by the caller (common.GEOMETRY), so that
    this module does not import common.py."""
    xy_range: float                            # cube centre uniform in [-xy_range, xy_range]^2
    cube_half: float                           # half edge of the cube
    table_half: float                          # half size of the table plane


def hsv_to_rgb(h, s, v):
    """h, s, v in [0, 1] -> r, g, b in [0, 1] (the six-sector piecewise definition)."""
    i = int(h * 6.0) % 6
    f = h * 6.0 - math.floor(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    return [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]


# --- appearance samplers: rng -> (cube_rgba, table_rgba, light_pos, light_diffuse) ----------
def easy_appearance(rng):
    """Everything fixed (the original project's values); draws nothing from rng."""
    return EASY_CUBE_RGBA, EASY_TABLE_RGBA, EASY_LIGHT_POS, EASY_LIGHT_DIFFUSE


# hard's sampling ranges (uniform lo, hi), named so the docs can quote them (tools/claims.toml)
HARD_RANGES = {
    "hue": (0.0, 1.0), "saturation": (0.6, 1.0), "value": (0.5, 1.0),
    "table grey": (0.25, 0.85), "table tint": (0.9, 1.1),       # green and blue, x grey
    "light xy m": (-0.5, 0.5), "light height m": (0.9, 1.4), "light diffuse": (0.4, 1.0),
}


def hard_appearance(rng):
    """Cube hue over the whole wheel (S 0.6-1, V 0.5-1), a near-grey table (0.25-0.85, green
    and blue tinted x0.9-1.1), light x, y in +-0.5 m at 0.9-1.4 m, diffuse 0.4-1.0 (the
    ranges of HARD_RANGES). The draw order is the data: changing it re-draws every hard
    image."""
    R = HARD_RANGES
    r, g, b = hsv_to_rgb(rng.uniform(*R["hue"]), rng.uniform(*R["saturation"]),
                         rng.uniform(*R["value"]))
    grey = rng.uniform(*R["table grey"])
    table = (grey, grey * rng.uniform(*R["table tint"]), grey * rng.uniform(*R["table tint"]),
             1.0)
    light = (rng.uniform(*R["light xy m"]), rng.uniform(*R["light xy m"]),
             rng.uniform(*R["light height m"]))
    return (r, g, b, 1.0), table, light, rng.uniform(*R["light diffuse"])


def wild_appearance(rng):
    """Any cube colour (WILD_RANGES: hue, saturation 0-1, value 0.1-1, so grey, white, black
    and dark cubes too) on a grey table (0.1-0.9, hard's green/blue tint), the cube redrawn
    until its CIE76 Delta E from the table is at least WILD_MIN_DELTA_E; hard's light. The
    table is drawn first, so that the redraws touch only the cube."""
    R, H = WILD_RANGES, HARD_RANGES
    grey = rng.uniform(*R["table grey"])
    table = (grey, grey * rng.uniform(*H["table tint"]), grey * rng.uniform(*H["table tint"]))
    for _ in range(10000):
        cube = hsv_to_rgb(rng.uniform(*R["hue"]), rng.uniform(*R["saturation"]),
                          rng.uniform(*R["value"]))
        if delta_e76(np.array(cube), np.array(table)) >= WILD_MIN_DELTA_E:
            break
    else:                                # cannot happen: black and white are ~50 apart from any grey
        raise RuntimeError("no cube colour far enough from the table")
    light = (rng.uniform(*H["light xy m"]), rng.uniform(*H["light xy m"]),
             rng.uniform(*H["light height m"]))
    return (*cube, 1.0), (*table, 1.0), light, rng.uniform(*H["light diffuse"])


# --- effect records ---------------------------------------------------------------------------
@dataclass(frozen=True)
class RenderEffects:
    """Scene changes drawn per image; the neutral value of each field leaves the scene as in
    scene.xml (a RenderEffects() renders byte-identical to hard, test_regimes checks it)."""
    shadows: bool = False                      # the light casts shadows
    shadow_map: int = 1024                     # shadow map size (px) when shadows are on
    textures: tuple = ()                       # kinds drawn with equal probability; () = none
    texture_period_m: tuple = (0.01, 0.05)     # checker period (one dark + one light tile)
    texture_contrast: tuple = (0.0, 0.15)      # amplitude, fraction of the table shade
    distractors: tuple = (0, 0)                # count, uniform over lo..hi inclusive


@dataclass(frozen=True)
class CameraEffects:
    """Image-side camera model, applied to the render in this order: exposure x white
    balance, Gaussian blur, sensor noise (variance I/g + read^2, 8-bit units), rounding to
    uint8, JPEG. Neutral values (the defaults) return the render unchanged."""
    exposure: tuple = (1.0, 1.0)               # overall gain
    white_balance: tuple = (1.0, 1.0)          # per-channel gain, drawn per channel
    blur_px: tuple = (0.0, 0.0)                # Gaussian sigma in pixels
    noise_gain: Optional[tuple] = None         # g (8-bit levels per electron); None = no noise
    read_noise: tuple = (0.0, 0.0)             # sigma_r in 8-bit levels
    jpeg_prob: float = 0.0                     # probability an image is JPEG-compressed
    jpeg_quality: tuple = (60, 95)             # inclusive


@dataclass(frozen=True)
class PbrEffects:
    """The pbr regime: the scene path-traced by Mitsuba 3 (render_pbr.py) instead
    of rasterised by MuJoCo. Pose and hard's appearance draws come first, then these, in
    this order (draw_pbr). Ranges are (lo, hi) of uniform draws."""
    light_side_m: tuple = (0.05, 0.40)         # square area light facing down at hard's light_pos
    sky: tuple = (0.1, 0.5)                    # radiance of the uniform environment
    alpha: tuple = (0.05, 0.35)                # GGX roughness of the cube's rough-plastic coat
    bevel_m: tuple = (0.0, 0.0015)             # edge (and corner) rounding radius
    texture_prob: float = 0.5                  # table noise on this fraction of the images
    texture_contrast: tuple = (0.03, 0.12)     # its Michelson contrast
    texture_scale_m: tuple = (0.003, 0.015)    # its Gaussian correlation length (sigma)
    exposure: tuple = (0.85, 1.15)             # times the automatic exposure
    auto_percentile: float = 99.0              # automatic exposure: this percentile of the
    auto_level: float = 0.8                    # per-pixel max channel maps to this linear level
    # irradiance (linear units) a light_diffuse-1 light gives 1 m straight below it; a uniform
    # sky of radiance s gives pi * s, so the sky fills a shadow by ~10-60 % of the light
    light_irradiance_1m: float = 2 * math.pi
    spp: int = 64                              # samples per pixel (stratified)
    rfilter: str = "gaussian"                  # reconstruction filter (Mitsuba's, sigma 0.5 px)
    max_depth: int = 5                         # path length: direct light + 3 bounces
    matte: bool = False                        # diffuse cube, no coat (test_pbr's camera check)
    variant: str = "llvm_ad_rgb"               # Mitsuba variant (chosen by measurement)
    threads: int = 1                           # render threads per worker process: more makes
                                               # llvm's film accumulation order, so its bytes, vary


# the records of regimes drawn by Mitsuba (Regime.pbr holds one)
MITSUBA_EFFECTS = (PbrEffects, WildEffects)


@dataclass(frozen=True)
class Regime:
    name: str
    id: int                                    # seed-stream id: fixed forever, never reused
    appearance: Callable                       # rng -> (cube, table, light_pos, diffuse)
    render: Optional[RenderEffects] = None     # render-side scene change, None = scene.xml
    camera: Optional[CameraEffects] = None     # image-side step after rendering
    n_train: int = 12000
    n_val: int = 2000
    per_image_streams: bool = False            # new regimes: True (see the module docstring)
    doc: str = ""
    pbr: Optional["PbrEffects"] = None         # drawn by Mitsuba, not MuJoCo: a PbrEffects
                                               # (render_pbr.py) or a WildEffects (render_pbr.WildScene)
    response: str = "linear"                   # the camera's response (responses.RESPONSES): how
                                               # pixel values map to linear intensity; v3
                                               # decodes through it before its colour model,
                                               # the networks before their first layer
    quick_val: Optional[int] = None            # the quick start renders only a per-commit
                                               # sample of this many val images (common.
                                               # quick_sample; None = the whole split): for
                                               # a regime too slow to render in CI (see
                                               # common.QUICK_NOTE and docs/reproduce.md, "The steps, in order")
    edge_radius_m: float = 0.0                 # the cube's edge radius v3's model assumes
                                               # (0 = sharp, MuJoCo's box); pbr's are drawn
                                               # per image, its one value was chosen on pbr
                                               # train (docs/v3.md "What was chosen on what")
    fit_regime: Optional[str] = None           # an evaluation-only regime: whatever a method
                                               # fits on train (v2's k) it fits on this
                                               # regime's train split (None = its own)
    cube: bool = True                          # False: the cube is drawn (pose, colour) but
                                               # not rendered (a detection set, DETECTION_SETS)
    blur_max_px: Optional[float] = None        # the widest camera blur (Gaussian sigma, px) v3's
                                               # fit may estimate (None: its SIGMA_MAX_PX, the
                                               # old path); pbr's was chosen on pbr train
                                               # (docs/v3.md "What was chosen on what")

    def describe(self):
        """JSON-ready summary for meta.json (the sampler by name, effects field by field)."""
        out = {"id": self.id, "appearance": self.appearance.__name__,
               "render": asdict(self.render) if self.render else None,
               "camera": asdict(self.camera) if self.camera else None,
               "per_image_streams": self.per_image_streams, "doc": self.doc}
        if self.pbr is not None:        # only then: the other regimes' meta.json stay as they were
            out["pbr"] = asdict(self.pbr)
        if not self.cube:               # likewise: only a detection set says so
            out["cube"] = False
        return out


@dataclass(frozen=True)
class Variant:
    """A robustness-table column: base regime's val images + one effect at a fixed severity."""
    name: str
    render: Optional[RenderEffects] = None
    camera: Optional[CameraEffects] = None
    base: str = "hard"
    n_val: int = 2000
    doc: str = ""
    n_train: int = 0                           # robustness columns: val only
    cube: bool = True                          # False: a detection set (DETECTION_SETS)

    def as_regime(self):
        """The variant as a regime record that shares its base's id, so its poses and
        appearance come from the base's streams (val only for a robustness column)."""
        b = REGISTRY[self.base]
        return Regime(self.name, b.id, b.appearance, self.render, self.camera, self.n_train,
                      self.n_val, b.per_image_streams, self.doc, response=b.response,
                      edge_radius_m=b.edge_radius_m, cube=self.cube, blur_max_px=b.blur_max_px)


FIELD_RENDER = RenderEffects(shadows=True, textures=TEXTURE_KINDS, distractors=(0, MAX_DISTRACTORS))
FIELD_CAMERA = CameraEffects(exposure=(0.75, 1.25), white_balance=(0.92, 1.08), blur_px=(0.0, 1.0),
                             noise_gain=(4.0, 40.0), read_noise=(0.0, 4.0), jpeg_prob=0.5,
                             jpeg_quality=(60, 95))

# v3's pbr choices (the edge radius, the response check) were made on the first this many pbr
# train images, when the split held no more (the first images of a larger split are the same)
PBR_CHOICE_N = 200

REGISTRY = {r.name: r for r in (
    Regime("easy", 0, easy_appearance,
           doc="red cube, grey table, one fixed light"),
    Regime("hard", 1, hard_appearance,
           doc="cube hue, table shade and the light drawn per image"),
    Regime("field", 2, hard_appearance, FIELD_RENDER, FIELD_CAMERA, per_image_streams=True,
           doc="hard + shadows, table texture, 0-4 distractors, camera exposure/blur/noise/JPEG"),
    # evaluation only for every headline method: nothing of theirs is trained or fitted on it
    # (v2's k comes from hard's train); its train split is where v3's settings may be chosen
    # (docs/v3.md: its first PBR_CHOICE_N images) and what the in-domain reference network
    # (methods.RECIPES["pbr_ref"]) trains on; the quick start renders a per-commit sample of 100 val
    # images, the full set (12 000 + 2 000) is its own step
    Regime("pbr", 3, hard_appearance, n_train=12000, per_image_streams=True, pbr=PbrEffects(),
           response="srgb", quick_val=100, fit_regime="hard", edge_radius_m=0.00075,
           blur_max_px=1.8,
           doc="hard's draws path-traced by Mitsuba 3: area light, sky, rough plastic, bevel, "
               "table noise, auto exposure, sRGB"),
    # evaluation only, like pbr: a harder look to measure on (any cube colour, suns, near-mirror
    # gloss, wood, a drawn film curve the user would not know: its response is `estimate`);
    # edge radius and blur bound are pbr's (the same bevel draw and reconstruction filter);
    # the quick start renders a per-commit sample of 40 val images
    Regime("wild", 4, wild_appearance, n_train=4000, n_val=500, per_image_streams=True,
           pbr=WildEffects(), response="estimate", quick_val=40, fit_regime="hard",
           edge_radius_m=0.00075, blur_max_px=1.8,
           doc="any cube colour (Delta E >= 15 from the table) path-traced by Mitsuba 3: area "
               "light or sun, near-mirror to rough gloss, plain/noise/wood tables, exposure, "
               "white balance, vignetting, sensor noise, drawn film curve, JPEG"),
)}

# single effects at fixed severity; the drawn parts that remain (distractor placement, checker
# period and phase, noise realisation) use the field ranges
_NOISE_MILD = CameraEffects(noise_gain=(40.0, 40.0), read_noise=(0.0, 0.0))
_NOISE_HARSH = CameraEffects(noise_gain=(4.0, 4.0), read_noise=(4.0, 4.0))
VARIANTS = {v.name: v for v in (
    Variant("shadows", RenderEffects(shadows=True), doc="shadows on"),
    Variant("checker", RenderEffects(textures=("checker",), texture_contrast=(0.15, 0.15)),
            doc="checker table, 15 % contrast, period 1-5 cm"),
    Variant("grain", RenderEffects(textures=("grain",), texture_contrast=(0.15, 0.15)),
            doc="random-dot grain table, 15 % contrast"),
    Variant("distract1", RenderEffects(distractors=(1, 1)), doc="one distractor"),
    Variant("distract4", RenderEffects(distractors=(4, 4)), doc="four distractors"),
    *[Variant(f"blur{s:g}", camera=CameraEffects(blur_px=(s, s)), doc=f"Gaussian blur sigma {s:g} px")
      for s in (0.5, 1.0, 1.5)],
    Variant("noise_mild", camera=_NOISE_MILD, doc="sensor noise g 40, sigma_r 0 (field's mildest)"),
    Variant("noise_harsh", camera=_NOISE_HARSH, doc="sensor noise g 4, sigma_r 4 (field's harshest)"),
    *[Variant(f"jpeg{q}", camera=CameraEffects(jpeg_prob=1.0, jpeg_quality=(q, q)),
              doc=f"JPEG quality {q}") for q in (90, 75, 50)],
    *[Variant(f"exposure{e:g}", camera=CameraEffects(exposure=(e, e)), doc=f"exposure x{e:g}")
      for e in (0.75, 1.25)],
)}

# the detection sets (analyses/detection.py). `nocube` is field exactly -- its seed streams
# (field's id, so every draw: pose, appearance, texture, camera, distractors), its effects --
# with the cube taken out of the rendered scene (its geom hidden, so it casts no shadow
# either): what each method answers where there is no cube. Not a robustness column and not
# a registered regime (no method has a tracked run on it); it has a train split, on which
# analyses/detection.py chooses each method's score threshold, and a val split it reports on.
DETECTION_SETS = {v.name: v for v in (
    Variant("nocube", FIELD_RENDER, FIELD_CAMERA, base="field", n_train=1000, n_val=2000,
            cube=False, doc="field's draws and effects, the cube taken off the table"),
)}

# the robustness table's columns in order: the clean reference, each effect alone, all at once
ROBUSTNESS_COLUMNS = ("hard", *VARIANTS, "field")
# the cross-renderer table's columns (analyses/renderers.py): MuJoCo's clean and field regimes, then
# every regime drawn by another renderer
RENDERER_COLUMNS = ("hard", "field", *(n for n, r in REGISTRY.items() if r.pbr is not None))


def get(name):
    """The regime (or variant, as a regime record) called name; unknown -> one-line UserError."""
    if name in REGISTRY:
        return REGISTRY[name]
    if name in VARIANTS:
        return VARIANTS[name].as_regime()
    if name in DETECTION_SETS:
        return DETECTION_SETS[name].as_regime()
    raise UserError(f"unknown regime {name!r} (regimes: {', '.join(REGISTRY)}; "
                    f"variants: {', '.join(VARIANTS)}; detection sets: {', '.join(DETECTION_SETS)})")


# --- drawing one image's parameters -------------------------------------------------------------
def draw_image(reg, seed, split, i, seq_rng=None, *, geo):
    """Every random choice for image i of `split` as a plain dict (picklable, for the workers
    and the side file). Sequential regimes draw pose and appearance from seq_rng, the split's
    stream, which the caller advances image after image. geo: the scene's Geometry
    (common.GEOMETRY)."""
    s = SPLITS.index(split)
    key = [int(seed), reg.id, s, int(i)]
    rng = np.random.default_rng(key) if reg.per_image_streams else seq_rng
    x, y = rng.uniform(-geo.xy_range, geo.xy_range, size=2)
    yaw = rng.uniform(0.0, 2 * math.pi)
    cube, table, light_pos, diffuse = reg.appearance(rng)
    d = {"x": float(x), "y": float(y), "yaw": float(yaw), "cube_rgba": tuple(cube),
         "table_rgba": tuple(table), "light_pos": tuple(light_pos), "light_diffuse": float(diffuse),
         "key": key, "texture": None, "distractors": [], "camera": None}
    if isinstance(reg.pbr, WildEffects):
        d["wild"] = draw_wild(rng, reg.pbr, d["cube_rgba"], d["table_rgba"])
    elif reg.pbr is not None:
        d["pbr"] = draw_pbr(rng, reg.pbr)
    if reg.render is None and reg.camera is None:
        return d
    fx = rng if reg.per_image_streams else np.random.default_rng(key + [FX_TAG])
    if reg.render is not None and reg.render.textures:
        d["texture"] = draw_texture(fx, reg.render)
    if reg.camera is not None:
        d["camera"] = draw_camera(fx, reg.camera)
    if reg.render is not None and reg.render.distractors[1] > 0:
        # last: rejection sampling draws a variable amount, and nothing comes after it
        d["distractors"] = draw_distractors(fx, reg.render, x, y, geo.cube_half)
    return d


def draw_pbr(rng, fx):
    """The pbr regime's draws after pose and appearance: every value is drawn on every image
    (a fixed count, so the order is the data), and the unused ones recorded as what shaped
    the image (texture contrast / scale NaN on an untextured table). `seed` seeds Mitsuba's
    sampler; the table noise comes from <image key> + [PBR_NOISE_TAG]."""
    side = float(rng.uniform(*fx.light_side_m))
    sky = float(rng.uniform(*fx.sky))
    alpha = float(rng.uniform(*fx.alpha))
    bevel = float(rng.uniform(*fx.bevel_m))
    textured = bool(rng.random() < fx.texture_prob)
    contrast = float(rng.uniform(*fx.texture_contrast))
    scale = float(rng.uniform(*fx.texture_scale_m))
    exposure = float(rng.uniform(*fx.exposure))
    seed = int(rng.integers(0, 2 ** 32))
    if not textured:
        contrast = scale = float("nan")
    return {"light_side_m": side, "sky": sky, "alpha": float("nan") if fx.matte else alpha,
            "bevel_m": bevel, "textured": textured, "texture_contrast": contrast,
            "texture_scale_m": scale, "exposure": exposure, "seed": seed}


PBR_COLUMNS = ("light_side_m", "sky", "alpha", "bevel_m", "textured", "texture_contrast",
               "texture_scale_m", "exposure", "seed")


def draw_texture(rng, fx):
    kind = fx.textures[int(rng.integers(len(fx.textures)))]
    period = float(rng.uniform(*fx.texture_period_m))
    contrast = float(rng.uniform(*fx.texture_contrast))
    phase = rng.uniform(0.0, 1.0, size=2) * period
    if kind != "checker":          # recorded as what shaped the image: no period, no phase
        period, phase = float("nan"), np.full(2, np.nan)
    if kind == "plain":
        contrast = 0.0
    return {"kind": kind, "period_m": period, "contrast": contrast,
            "phase_m": tuple(float(p) for p in phase)}


def draw_camera(rng, cam):
    gain = float(rng.uniform(*cam.exposure))
    wb = tuple(float(w) for w in rng.uniform(*cam.white_balance, size=3))
    blur = float(rng.uniform(*cam.blur_px))
    g = float(rng.uniform(*cam.noise_gain)) if cam.noise_gain else 0.0      # 0 = no noise
    read = float(rng.uniform(*cam.read_noise)) if cam.noise_gain else 0.0
    jpeg = bool(rng.random() < cam.jpeg_prob)
    q = int(rng.integers(cam.jpeg_quality[0], cam.jpeg_quality[1] + 1))
    return {"gain": gain, "wb": wb, "blur_px": blur, "noise_gain": g, "read_noise": read,
            "jpeg_quality": q if jpeg else 0}


# --- distractors: footprints in the table plane and rejection sampling -------------------------
def draw_distractors(rng, fx, cube_x, cube_y, cube_half, max_tries=10000):
    """n ~ U{lo..hi} distractors, each drawn whole (type, centre, yaw, sizes, colour) and
    redrawn until its footprint keeps CLEARANCE_M from the cube's circumscribed circle (the
    cube of half edge cube_half) and touches no earlier distractor."""
    n = int(rng.integers(fx.distractors[0], fx.distractors[1] + 1))
    cube_r = cube_half * math.sqrt(2.0) + CLEARANCE_M
    cube_core = np.array([[cube_x, cube_y]])
    out, shapes = [], []
    for _ in range(n):
        for _try in range(max_tries):
            t = DISTRACTOR_TYPES[int(rng.integers(len(DISTRACTOR_TYPES)))]
            cx, cy = rng.uniform(-0.14, 0.14, size=2)
            yaw = rng.uniform(0.0, 2 * math.pi)
            u = rng.uniform(0.0, 1.0, size=3)
            h, s, v = rng.uniform(0.0, 1.0), rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.0)
            size = distractor_size(t, u)
            core, rad = footprint(t, cx, cy, yaw, size)
            if core_distance(core, cube_core) - rad < cube_r:
                continue
            if any(core_distance(core, c2) - rad - r2 <= 0.0 for c2, r2 in shapes):
                continue
            shapes.append((core, rad))
            out.append({"type": t, "x": float(cx), "y": float(cy), "yaw": float(yaw),
                        "size": tuple(float(z) for z in size), "rgb": tuple(hsv_to_rgb(h, s, v))})
            break
        else:
            raise RuntimeError(f"no room for distractor {len(out) + 1} after {max_tries} draws")
    return out


def distractor_size(t, u):
    """Three unit uniforms -> MuJoCo geom size for type t (unused entries 0):
    sphere (r), cylinder (r, half-height), disc (r, half-thickness), mat (long half-side,
    short half-side = 0.3-0.67 of it, half-thickness), capsule (r, half-length)."""
    if t == "sphere":
        return (0.01 + 0.01 * u[0], 0.0, 0.0)
    if t == "cylinder":
        return (0.01 + 0.01 * u[0], 0.005 + 0.015 * u[1], 0.0)
    if t == "disc":
        return (0.015 + 0.02 * u[0], 0.001 + 0.001 * u[1], 0.0)
    if t == "mat":
        a = 0.015 + 0.025 * u[0]
        return (a, a * (0.3 + 0.37 * u[1]), 0.001 + 0.001 * u[2])
    if t == "capsule":
        return (0.007 + 0.005 * u[0], 0.015 + 0.015 * u[1], 0.0)
    raise ValueError(t)


def distractor_height(t, size):
    """z of the geom centre when it rests on the table."""
    return {"sphere": size[0], "cylinder": size[1], "disc": size[1], "mat": size[2],
            "capsule": size[0]}[t]


def footprint(t, x, y, yaw, size):
    """Vertical projection on the table as (core, radius): the set of points within radius of
    the core, a point (sphere, cylinder, disc), a segment (capsule) or a rectangle (mat)."""
    c, s = math.cos(yaw), math.sin(yaw)
    if t == "mat":
        a, b = size[0], size[1]
        local = np.array([[a, b], [-a, b], [-a, -b], [a, -b]])       # counter-clockwise
        return local @ np.array([[c, s], [-s, c]]) + [x, y], 0.0
    if t == "capsule":
        hl = size[1]
        return np.array([[x + hl * c, y + hl * s], [x - hl * c, y - hl * s]]), size[0]
    return np.array([[x, y]]), size[0]


def _point_segment(p, a, b):
    ab = b - a
    L = ab @ ab
    t = 0.0 if L == 0.0 else min(1.0, max(0.0, (p - a) @ ab / L))
    return float(np.hypot(*(p - a - t * ab)))


def _cross(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _segment_distance(p, q, a, b):
    if (_cross(p, q, a) * _cross(p, q, b) < 0) and (_cross(a, b, p) * _cross(a, b, q) < 0):
        return 0.0                                       # proper crossing
    return min(_point_segment(p, a, b), _point_segment(q, a, b),
               _point_segment(a, p, q), _point_segment(b, p, q))


def _edges(core):
    return [(core[k], core[(k + 1) % len(core)]) for k in range(len(core))] if len(core) > 2 \
        else [(core[0], core[-1])]


def _inside(p, poly):
    """p inside (or on) a counter-clockwise convex polygon; cores with < 3 points have none."""
    return len(poly) > 2 and all(_cross(a, b, p) >= 0 for a, b in _edges(poly))


def core_distance(A, B):
    """Euclidean distance between two cores (0 when they touch or one contains the other)."""
    if any(_inside(p, B) for p in A) or any(_inside(p, A) for p in B):
        return 0.0
    return min(_segment_distance(p, q, a, b) for p, q in _edges(A) for a, b in _edges(B))


# --- turning drawn parameters into pixels -------------------------------------------------------
def texel_centres(table_half):
    """World coordinate (m) of the texel centres along one axis of the table texture (a
    table of half size table_half): column c sits at x = centres[c], row r at
    y = -centres[r] (row 0 at +y, as MuJoCo maps a 2-D texture onto a plane; test_regimes
    checks it on a render)."""
    w = 2 * table_half / TEX_SIZE
    return (np.arange(TEX_SIZE) + 0.5) * w - table_half, w


def _square_wave_box(t, phase, period, w):
    """Mean over [t - w/2, t + w/2] of the +-1 square wave that is +1 on [phase, phase + P/2):
    the texel's exact area average, so tile edges do not snap to the texel grid."""
    def integral(z):                     # antiderivative: a triangle wave, zero at the phase
        m = np.mod(z - phase, period)
        return np.where(m < period / 2, m, period - m)
    return (integral(t + w / 2) - integral(t - w / 2)) / w


def texture_image(tex, key, table_half):
    """(TEX_SIZE, TEX_SIZE, 3) uint8 grey pattern that multiplies the table's own colour:
    tiles (or dots) of relative brightness 1 and (1 - c) / (1 + c), c = contrast, so the
    Michelson contrast (hi - lo) / (hi + lo) of the table is c and the pattern is tinted by
    the table shade. The bright level is the drawn shade itself because OpenGL clamps the
    lit colour to 1 before it modulates a texture: a texture carrying the colour would lose
    all light fall-off wherever the light sums past 1 (most hard lights do), and a texture
    above 1 cannot exist. A plain texture is all 255 and renders exactly as no texture.
    table_half: half size of the table plane (common.GEOMETRY.table_half)."""
    n = TEX_SIZE

    def level(p):                        # pattern value(s) in [-1, 1] -> uint8 grey
        c = tex["contrast"]
        return np.rint(255.0 * (1.0 + c * np.asarray(p, np.float64)) / (1.0 + c)).astype(np.uint8)

    # written per kind so that no (n, n) float array is built: this runs once per image
    if tex["kind"] == "plain":
        g = np.full((n, n), 255, np.uint8)
    elif tex["kind"] == "grain":
        import cv2
        k = n // GRAIN_TEXELS
        dots = np.random.default_rng(list(key) + [GRAIN_TAG]).integers(0, 2, size=(k, k))
        # nearest-neighbour upscaling = each dot repeated over GRAIN_TEXELS x GRAIN_TEXELS
        g = cv2.resize(level(np.array([-1.0, 1.0]))[dots], (n, n), interpolation=cv2.INTER_NEAREST)
    elif tex["kind"] == "checker":
        t, w = texel_centres(table_half)
        qx = _square_wave_box(t, tex["phase_m"][0], tex["period_m"], w)
        qy = _square_wave_box(-t, tex["phase_m"][1], tex["period_m"], w)
        # p = qy (x) qx; rows share a few distinct qy values (+-1 inside a tile), so grade
        # one texture row per distinct value and copy it to every row that has it
        levels, inv = np.unique(qy, return_inverse=True)
        g = level(np.multiply.outer(levels, qx))[inv.ravel()]
    else:
        raise ValueError(tex["kind"])
    return np.repeat(g[:, :, None], 3, axis=2)


def apply_camera(img, cam, key):
    """The camera model on one uint8 render (see CameraEffects for the order). Noise is drawn
    from key + [NOISE_TAG]. Values are kept in float until one rounding to uint8 (saturation
    clips there, like an ADC); JPEG, which needs uint8, comes after it."""
    import cv2
    x = np.asarray(img, np.float64) * (cam["gain"] * np.asarray(cam["wb"]))
    if cam["blur_px"] > 0:               # sigma 0 would make OpenCV derive sigma from ksize
        x = cv2.GaussianBlur(x, (0, 0), sigmaX=cam["blur_px"], sigmaY=cam["blur_px"],
                             borderType=cv2.BORDER_REFLECT_101)
    if cam["noise_gain"] > 0:
        std = np.sqrt(np.maximum(x, 0.0) / cam["noise_gain"] + cam["read_noise"] ** 2)
        x = x + std * np.random.default_rng(list(key) + [NOISE_TAG]).standard_normal(x.shape)
    out = np.clip(np.rint(x), 0, 255).astype(np.uint8)
    return jpeg_roundtrip(out, cam["jpeg_quality"])


def jpeg_roundtrip(img, quality):
    """A uint8 RGB image through OpenCV's JPEG encoder and decoder at `quality` (0 = none)."""
    if not quality:
        return img
    import cv2
    # OpenCV's codec assumes BGR: without the swap the luma weights of R and B trade places
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


# --- the side file: every draw, one column per quantity ------------------------------------------
def params_columns(draws):
    """List of draw dicts -> dict of arrays for <split>_params.npz (NaN / -1 where unused)."""
    n, m = len(draws), MAX_DISTRACTORS
    col = {"cube_rgb": np.array([d["cube_rgba"][:3] for d in draws], np.float64).reshape(n, 3),
           "table_rgb": np.array([d["table_rgba"][:3] for d in draws], np.float64).reshape(n, 3),
           "light_pos": np.array([d["light_pos"] for d in draws], np.float64).reshape(n, 3),
           "light_diffuse": np.array([d["light_diffuse"] for d in draws], np.float64),
           "texture_kind": np.full(n, -1, np.int8), "texture_period_m": np.full(n, np.nan),
           "texture_contrast": np.full(n, np.nan), "texture_phase_m": np.full((n, 2), np.nan),
           "n_distractors": np.zeros(n, np.int8), "distractor_type": np.full((n, m), -1, np.int8),
           "distractor_pose": np.full((n, m, 3), np.nan), "distractor_size": np.full((n, m, 3), np.nan),
           "distractor_rgb": np.full((n, m, 3), np.nan),
           "exposure_gain": np.ones(n), "white_balance": np.ones((n, 3)), "blur_px": np.zeros(n),
           "noise_gain": np.zeros(n), "read_noise": np.zeros(n),
           "jpeg_quality": np.zeros(n, np.int16),
           "texture_kinds": np.array(TEXTURE_KINDS), "distractor_types": np.array(DISTRACTOR_TYPES)}
    for i, d in enumerate(draws):
        if d["texture"]:
            t = d["texture"]
            col["texture_kind"][i] = TEXTURE_KINDS.index(t["kind"])
            col["texture_period_m"][i], col["texture_contrast"][i] = t["period_m"], t["contrast"]
            col["texture_phase_m"][i] = t["phase_m"]
        col["n_distractors"][i] = len(d["distractors"])
        for k, o in enumerate(d["distractors"]):
            col["distractor_type"][i, k] = DISTRACTOR_TYPES.index(o["type"])
            col["distractor_pose"][i, k] = (o["x"], o["y"], o["yaw"])
            col["distractor_size"][i, k] = o["size"]
            col["distractor_rgb"][i, k] = o["rgb"]
        if d["camera"]:
            c = d["camera"]
            col["exposure_gain"][i], col["white_balance"][i] = c["gain"], c["wb"]
            col["blur_px"][i], col["noise_gain"][i] = c["blur_px"], c["noise_gain"]
            col["read_noise"][i], col["jpeg_quality"][i] = c["read_noise"], c["jpeg_quality"]
    if any("pbr" in d for d in draws):   # pbr columns only for pbr: the others' files stay as they were
        for k in PBR_COLUMNS:
            dtype = {"textured": bool, "seed": np.uint32}.get(k, np.float64)
            col["pbr_" + k] = np.array([d["pbr"][k] for d in draws], dtype)
        # measured by the renderer, not drawn: gen_dataset fills it in (linear = decoded
        # pixel / (auto_gain * exposure))
        col["pbr_auto_gain"] = np.array([d.get("auto_gain", np.nan) for d in draws], np.float64)
    if any("wild" in d for d in draws):  # likewise: wild columns only for wild
        col.update(wild_columns(draws))
    return col
