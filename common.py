"""Shared definitions for every step: scene constants, yaw fold, projection, data loading, scoring.

Nothing in this file reads or writes anything on import. Every other script imports its
constants from here instead of retyping them, so that the classical baselines, the networks
and the export checks all agree on one convention and are scored by one function,
`pose_metrics()`.

Conventions (checked by test_common.py, on paper and by rendering):
  * world frame: table plane z = 0, camera `top` at (0, 0, CAM_HEIGHT) looking down -z;
  * image: u (column) grows with +x, v (row) grows with -y; pixel (i, j) is the sample whose
    centre sits at continuous coordinate (j + 0.5, i + 0.5), so the optical axis passes
    through the pixel-index coordinate ((W - 1) / 2, (H - 1) / 2) = (63.5, 63.5) at 128 px;
  * pose: (x, y) of the cube centre in metres, yaw in radians; yaw is only defined modulo
    90 degrees because the cube looks the same after a quarter turn.
"""
import contextlib
import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
SCENE_XML = ROOT / "scene.xml"
DATA_DIR = ROOT / "data"
RUNS_DIR = ROOT / "runs"
OUT_DIR = ROOT / "out"

# --- scene constants (must match scene.xml; test_common.py parses it) ----------------------
CAM_HEIGHT = 0.45        # m, camera `top` above the table
FOVY_DEG = 45.0          # vertical field of view of `top`
CUBE_HALF = 0.03         # m, half edge of the cube; its centre rests at z = CUBE_HALF
TABLE_HALF = 0.40        # m, half size of the table plane
XY_RANGE = 0.075         # m, cube centre sampled uniformly in [-XY_RANGE, XY_RANGE]^2
IMG = 128                # px, rendered images are IMG x IMG RGB uint8

# The regimes are records in regimes.py (seed-stream id, samplers, effects, sizes); this is
# their names in registry order. regimes.py imports nothing from the repo: its own data
# (SPLITS, the easy regime's fixed appearance, UserError) are re-exported here for every
# importer, and it gets the geometry a draw needs as GEOMETRY, passed in by the caller.
from regimes import (REGISTRY as _REGIME_REGISTRY, VARIANTS, DETECTION_SETS, SPLITS,  # noqa: E402,F401
                     get as get_regime, EASY_CUBE_RGBA, EASY_TABLE_RGBA, EASY_LIGHT_POS, EASY_LIGHT_DIFFUSE,
                     Geometry, UserError, draw_image as _draw_image)
REGIMES = tuple(_REGIME_REGISTRY)
GEOMETRY = Geometry(xy_range=XY_RANGE, cube_half=CUBE_HALF, table_half=TABLE_HALF)
LABEL_COLUMNS = ["x", "y", "sin4yaw", "cos4yaw", "yaw"]

# --- the classical detector's masks (OpenCV HSV: H in 0..180, S and V in 0..255) ------------
SAT_MIN_S, SAT_MIN_V = 90, 40                    # `sat`: any hue, saturated and not black
RED_HUE_LO, RED_HUE_HI = 10, 170                 # `red`: H <= 10 or H >= 170 ...
RED_MIN_S, RED_MIN_V = 100, 50                   # ... and S >= 100, V >= 50
MIN_AREA_PX = 30.0                               # contour area floor; the cube covers ~480 px^2

# --- yaw fold -------------------------------------------------------------------------------
YAW_FOLD = 4                                     # a square repeats every 2*pi / 4
YAW_PERIOD = 2 * math.pi / YAW_FOLD              # pi / 2


class Terminated(KeyboardInterrupt):
    """SIGTERM (`kill PID`, a job scheduler's stop) raised in the main thread: a subclass of
    KeyboardInterrupt, so every cleanup written for Ctrl-C (temporary files removed, render
    workers stopped) runs for it too."""


def _on_sigterm(signum, frame):
    raise Terminated()


def run_main(main):
    """Run a script's main() turning UserError into a one-line message and exit status 2,
    Ctrl-C into 'interrupted' (130) and SIGTERM into 'terminated' (143), each after the
    script's cleanup has run: without the handler SIGTERM ends Python at once, leaving
    temporary files and orphaned worker processes behind (a killed pbr render's workers went
    on rendering for minutes)."""
    import signal
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return main()
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except Terminated:
        print("terminated", file=sys.stderr)
        sys.exit(143)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)


@contextlib.contextmanager
def process_pool(workers, initializer=None, initargs=()):
    """A ProcessPoolExecutor of `workers` spawned processes (a fresh interpreter each: no GL
    or thread state is forked) that stops promptly: on any exception, Ctrl-C or SIGTERM
    (run_main's Terminated) its workers are terminated and its queued tasks cancelled,
    instead of `with ProcessPoolExecutor` waiting for every task already submitted."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    ex = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                             initializer=initializer, initargs=initargs)
    try:
        yield ex
    except BaseException:
        for p in list((ex._processes or {}).values()):   # no public API stops a busy worker
            p.terminate()
        ex.shutdown(wait=True, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def setup_gl():
    """Default MUJOCO_GL to egl (call before importing mujoco): a headless machine has no
    display for glfw, and llvmpipe behind EGL renders without one."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    return os.environ["MUJOCO_GL"]


def yaw_to_target(yaw):
    """yaw (rad) -> (sin 4yaw, cos 4yaw): a seamless target where yaw and yaw + 90 deg coincide."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.sin(YAW_FOLD * yaw), np.cos(YAW_FOLD * yaw)], axis=-1)


def target_to_yaw(s, c):
    """Inverse of yaw_to_target, folded into [0, pi/2)."""
    yaw = np.arctan2(np.asarray(s, np.float64), np.asarray(c, np.float64)) / YAW_FOLD
    return fold_yaw(yaw)


def fold_yaw(yaw):
    """Any angle (rad) -> its representative in [0, pi/2)."""
    y = np.mod(np.asarray(yaw, dtype=np.float64), YAW_PERIOD)
    return np.where(y >= YAW_PERIOD, 0.0, y)     # mod can round up to the period itself


def yaw_distance(a, b):
    """Folded angular distance (rad) between yaws: 89 deg and 1 deg are 2 deg apart."""
    d = np.mod(np.asarray(a, np.float64) - np.asarray(b, np.float64), YAW_PERIOD)
    return np.minimum(d, YAW_PERIOD - d)


# --- the camera: one description, read by every projection ----------------------------------
CAMERA_FIELDS = ("width", "height", "fovy_deg", "fx", "fy", "cx", "cy", "camera_height_m",
                 "cube_half_m", "response")


@dataclass(frozen=True)
class CameraSpec:
    """The overhead camera and the cube it looks at: everything v3's model and the
    projections below take from the scene. The default is the scene's (scene.xml's `top`,
    the constants above); `predict.py --camera FILE` reads another with load_camera.
    width, height     image size in px (predict reads 128 x 128 images only)
    fx, fy            focal lengths in px; fovy_deg, when the camera was given by its
                      vertical field of view (MuJoCo's square pixels: fx = fy =
                      (height / 2) / tan(fovy / 2)), else None
    cx, cy            the optical axis in pixel-index coordinates (pixel j's centre at j,
                      OpenCV's convention): (W - 1) / 2, (H - 1) / 2 for a centred axis
    camera_height_m   the camera's height above the table, looking straight down
    cube_half_m       half the cube's edge; its centre rests at this height
    response          the camera's tone response, a RESPONSE_NAMES name (v3 and the
                      networks decode it: baseline_v3.linearised, to_nchw; "estimate": v3
                      estimates a gamma per image, the networks refuse it); None
                      = not given (a --camera file without it): the regime's response is
                      kept, and it differs from no camera's"""
    width: int = IMG
    height: int = IMG
    fx: float = None
    fy: float = None
    cx: float = None
    cy: float = None
    camera_height_m: float = CAM_HEIGHT
    cube_half_m: float = CUBE_HALF
    response: str = "linear"
    fovy_deg: float = FOVY_DEG

    def __post_init__(self):
        # the focal length is computed by exactly the expression the constants always used,
        # so the default camera's projections stay bit-identical
        if self.fy is None:
            f = (self.height / 2.0) / math.tan(math.radians(self.fovy_deg) / 2.0)
            object.__setattr__(self, "fy", f)
            if self.fx is None:
                object.__setattr__(self, "fx", f)
        if self.cx is None:
            object.__setattr__(self, "cx", (self.width - 1) / 2.0)
        if self.cy is None:
            object.__setattr__(self, "cy", (self.height - 1) / 2.0)

    def as_dict(self):
        """The JSON form load_camera reads back (fovy_deg or fx..cy, as it was given)."""
        d = {"width": self.width, "height": self.height}
        if self.fovy_deg is not None:
            d["fovy_deg"] = self.fovy_deg
        else:
            d.update(fx=self.fx, fy=self.fy, cx=self.cx, cy=self.cy)
        d.update(camera_height_m=self.camera_height_m, cube_half_m=self.cube_half_m)
        if self.response is not None:
            d["response"] = self.response
        return d

    @property
    def px_per_m(self):
        """Scale (vertical focal) on the plane through the cube centre."""
        return self.fy / (self.camera_height_m - self.cube_half_m)

    @property
    def silhouette_scale(self):
        """How much larger (in area) the cube's image is than under the default camera:
        area floors in pixels are scaled by it."""
        return (self.fx * self.fy) / (DEFAULT_CAMERA.fx * DEFAULT_CAMERA.fy) * \
            ((DEFAULT_CAMERA.camera_height_m - DEFAULT_CAMERA.cube_half_m)
             / (self.camera_height_m - self.cube_half_m)) ** 2 * \
            (self.cube_half_m / DEFAULT_CAMERA.cube_half_m) ** 2

    def differences(self, other):
        """The fields in which two cameras differ, as 'name value (other value)' strings;
        [] when they are the same camera (a focal length given as fovy_deg or as fx, fy is
        compared as the focal length)."""
        out = []
        for k in ("width", "height", "camera_height_m", "cube_half_m", "response"):
            a, b = getattr(self, k), getattr(other, k)
            if k == "response" and None in (a, b):
                continue                   # not given: whichever the regime's is
            if (a != b) if isinstance(a, str) else not math.isclose(a, b, rel_tol=1e-9):
                out.append(f"{k} {a:g} ({b:g})" if not isinstance(a, str) else f"{k} {a} ({b})")
        same_f = all(math.isclose(getattr(self, k), getattr(other, k), rel_tol=1e-9)
                     for k in ("fx", "fy"))
        if not same_f:
            if self.fovy_deg is not None and other.fovy_deg is not None:
                out.append(f"fovy_deg {self.fovy_deg:g} ({other.fovy_deg:g})")
            else:
                out += [f"{k} {getattr(self, k):.4g} ({getattr(other, k):.4g})" for k in ("fx", "fy")
                        if not math.isclose(getattr(self, k), getattr(other, k), rel_tol=1e-9)]
        out += [f"{k} {getattr(self, k):g} ({getattr(other, k):g})" for k in ("cx", "cy")
                if not math.isclose(getattr(self, k), getattr(other, k), rel_tol=1e-9, abs_tol=1e-9)]
        return out


DEFAULT_CAMERA = CameraSpec()


def _number(d, key, where, lo=None, hi=None, lo_open=True):
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise UserError(f"{where}: {key} must be a finite number, got {json.dumps(v)}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise UserError(f"{where}: {key} {v:g} must be {'>' if lo_open else '>='} {lo:g}")
    if hi is not None and v >= hi:
        raise UserError(f"{where}: {key} {v:g} must be < {hi:g}")
    return float(v)


def camera_from_dict(d, where="camera"):
    """A CameraSpec from its JSON form, every field checked; anything wrong is one UserError
    naming the field. Required: width, height, camera_height_m, cube_half_m and either
    fovy_deg or all of fx, fy, cx, cy; response optional (absent = None: the regime's)."""
    if not isinstance(d, dict):
        raise UserError(f"{where}: expected a JSON object with {', '.join(CAMERA_FIELDS)}")
    unknown = sorted(set(d) - set(CAMERA_FIELDS))
    if unknown:
        raise UserError(f"{where}: unknown field(s) {', '.join(unknown)} (known: "
                        f"{', '.join(CAMERA_FIELDS)})")
    missing = [k for k in ("width", "height", "camera_height_m", "cube_half_m") if k not in d]
    intr = [k for k in ("fx", "fy", "cx", "cy") if k in d]
    if "fovy_deg" in d and intr:
        raise UserError(f"{where}: give fovy_deg or fx, fy, cx, cy, not both")
    if "fovy_deg" not in d and len(intr) != 4:
        missing.append("fovy_deg (or fx, fy, cx, cy)" if not intr else
                       ", ".join(k for k in ("fx", "fy", "cx", "cy") if k not in d))
    if missing:
        raise UserError(f"{where}: missing field(s) {', '.join(missing)}")
    for k in ("width", "height"):
        v = d[k]
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise UserError(f"{where}: {k} must be a positive integer (px), got {json.dumps(v)}")
        if v != IMG:
            raise UserError(f"{where}: {k} {v} px: only {IMG} x {IMG} images are supported "
                            f"(predict reads {IMG} x {IMG}, the networks were trained on it)")
    half = _number(d, "cube_half_m", where, 0.0, 1.0)
    height = _number(d, "camera_height_m", where, 2 * half, 100.0)
    kw = {}
    if "fovy_deg" in d:
        kw["fovy_deg"] = _number(d, "fovy_deg", where, 0.0, 180.0)
    else:
        kw.update(fovy_deg=None, fx=_number(d, "fx", where, 0.0), fy=_number(d, "fy", where, 0.0),
                  cx=_number(d, "cx", where, 0.0, d["width"] - 1, lo_open=False),
                  cy=_number(d, "cy", where, 0.0, d["height"] - 1, lo_open=False))
    response = d.get("response")
    if response is not None and response not in RESPONSE_NAMES:
        raise UserError(f"{where}: response {json.dumps(response)} unknown (choose from "
                        f"{', '.join(RESPONSE_NAMES)})")
    return CameraSpec(width=d["width"], height=d["height"], camera_height_m=height,
                      cube_half_m=half, response=response, **kw)


def load_camera(path):
    """`--camera FILE`: a JSON camera, e.g. {"width": 128, "height": 128, "fovy_deg": 45.0,
    "camera_height_m": 0.45, "cube_half_m": 0.03, "response": "linear"} -> CameraSpec, or
    one UserError line naming what is wrong."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as e:
        raise UserError(f"--camera {path}: cannot read ({e.strerror or type(e).__name__})") from None
    except UnicodeDecodeError:
        raise UserError(f"--camera {path}: not UTF-8 text (expected a JSON camera)") from None
    try:
        d = json.loads(text)
    except ValueError as e:
        raise UserError(f"--camera {path}: not valid JSON ({str(e)[:100]})") from None
    return camera_from_dict(d, f"--camera {path}")


def _camera(size):
    """A projection's camera argument: a CameraSpec, or an image size (the default camera)."""
    if isinstance(size, CameraSpec):
        return size
    return DEFAULT_CAMERA if size == IMG else CameraSpec(width=size, height=size)


# --- overhead pinhole projection -------------------------------------------------------------
# Each takes the camera as `size`: an int is the default camera at that image size (what
# every caller passed before cameras existed), a CameraSpec is that camera.
def focal_px(size=IMG):
    """Vertical focal length in pixels of the camera (of `top` for a size x size render)."""
    return _camera(size).fy


def px_per_m(size=IMG):
    """Scale on the object plane through the cube centre (depth CAM_HEIGHT - CUBE_HALF)."""
    return _camera(size).px_per_m


def principal_point(size=IMG):
    """Optical axis in pixel-index coordinates: pixel j's centre is at j, so the axis sits
    between the two middle pixels, at (size - 1) / 2, not size / 2. A CameraSpec with
    cx != cy: its (cx, cy)."""
    cam = _camera(size)
    return cam.cy if cam.cx == cam.cy else (cam.cx, cam.cy)


def world_to_pixel(x, y, size=IMG):
    """Cube-centre-plane point (m) -> pixel-index coordinates (u right, v down)."""
    cam = _camera(size)
    d = cam.camera_height_m - cam.cube_half_m
    su, sv = cam.fx / d, cam.fy / d
    return cam.cx + np.asarray(x) * su, cam.cy - np.asarray(y) * sv


def pixel_to_world(u, v, size=IMG):
    """Inverse of world_to_pixel, on the plane through the cube centre."""
    cam = _camera(size)
    d = cam.camera_height_m - cam.cube_half_m
    su, sv = cam.fx / d, cam.fy / d
    return (np.asarray(u) - cam.cx) / su, (cam.cy - np.asarray(v)) / sv


def project_points(pts, size=IMG):
    """3-D world points (..., 3) -> pixel-index coordinates (..., 2) under the overhead pinhole.
    A point at height z is seen at depth CAM_HEIGHT - z, so higher points spread further out."""
    cam = _camera(size)
    pts = np.asarray(pts, dtype=np.float64)
    depth = cam.camera_height_m - pts[..., 2]
    return np.stack([cam.cx + cam.fx * pts[..., 0] / depth, cam.cy - cam.fy * pts[..., 1] / depth],
                    axis=-1)


def cube_corners(x, y, yaw, half=CUBE_HALF):
    """The cube's 8 corners (8, 3) in world coordinates for pose (x, y, yaw); bottom at z = 0
    (half: the cube's half edge)."""
    h = half
    local = np.array([[sx * h, sy * h] for sx in (-1, 1) for sy in (-1, 1)])
    c, s = math.cos(yaw), math.sin(yaw)
    xy = local @ np.array([[c, s], [-s, c]]) + np.array([x, y])           # rotate by +yaw
    return np.concatenate([np.c_[xy, np.zeros(4)], np.c_[xy, np.full(4, 2 * h)]], axis=0)


# --- the camera's tone response ------------------------------------------------------------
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


# --- poses and scoring ----------------------------------------------------------------------
def labels_to_pose(labels):
    """Label rows [x, y, sin4yaw, cos4yaw, yaw] -> pose rows [x, y, yaw]."""
    labels = np.asarray(labels, dtype=np.float64)
    return np.stack([labels[:, 0], labels[:, 1], labels[:, 4]], axis=1)


def outputs_to_pose(out):
    """Network outputs [x/XY_RANGE, y/XY_RANGE, sin4yaw, cos4yaw] -> pose rows [x, y, yaw]."""
    out = np.asarray(out, dtype=np.float64)
    return np.stack([out[:, 0] * XY_RANGE, out[:, 1] * XY_RANGE,
                     target_to_yaw(out[:, 2], out[:, 3])], axis=1)


def pose_errors(pred, true):
    """Per-row xy error (mm) and folded yaw error (deg); NaN where the method gave no answer."""
    pred, true = np.asarray(pred, np.float64), np.asarray(true, np.float64)
    xy = np.hypot(pred[:, 0] - true[:, 0], pred[:, 1] - true[:, 1]) * 1000.0
    yaw = np.degrees(yaw_distance(pred[:, 2], true[:, 2]))
    return xy, yaw


HIT_MM = 5.0      # "within 5 mm": an answer this close counts as having found the cube

ACCURACY_KEYS = ("median_xy_mm", "p95_xy_mm", "mean_xy_mm", "median_yaw_deg", "p95_yaw_deg",
                 "radial_bias_mm")
SCORING_KEYS = ("n", "n_detected", "detect_rate", "within_5mm") + ACCURACY_KEYS


def pose_metrics(pred, true):
    """THE scoring function. pred, true: (N, 3) rows [x_m, y_m, yaw_rad]; a pred row holding
    any NaN is a failed detection. Accuracy figures use detected rows only, which is why the
    detection rate must always be read beside them. Two figures are over ALL rows instead:
    detect_rate, and within_5mm, the fraction of images detected AND within HIT_MM of the
    truth -- an answer about the wrong object is detected, so only this one shows it.

    radial_bias_mm is the mean of (p - t) . t_hat, t_hat the unit vector of the true position
    away from the optical axis (positive = outward). Unlike the mean of |p| - |t| it is
    unbiased under isotropic noise: |t + e| - |t| averages |e|^2 / (2|t|) > 0 even when e
    has no direction. Rows whose truth sits on the axis have no t_hat and are left out of it."""
    pred, true = np.asarray(pred, np.float64), np.asarray(true, np.float64)
    if pred.shape != true.shape or pred.ndim != 2 or pred.shape[1] != 3:
        raise UserError(f"pose_metrics wants two (N, 3) arrays, got {pred.shape} and {true.shape}")
    # a NaN pred row means "not detected"; a NaN truth has no such meaning, and it would
    # pass silently into every figure as a NaN median (or drop out of within_5mm)
    bad = ~np.isfinite(true).all(axis=1)
    if bad.any():
        raise UserError(f"pose_metrics: {int(bad.sum())} truth row(s) hold NaN or inf (first: "
                        f"row {int(np.flatnonzero(bad)[0])}); the labels are corrupt")
    n = len(true)
    ok = ~np.isnan(pred).any(axis=1)
    m = {"n": int(n), "n_detected": int(ok.sum()), "detect_rate": float(ok.mean()) if n else 0.0}
    if not ok.any():
        return {**m, "within_5mm": 0.0, **{k: float("nan") for k in ACCURACY_KEYS}}
    xy, yaw = pose_errors(pred[ok], true[ok])
    m["within_5mm"] = float((xy <= HIT_MM).sum() / n)
    t = true[ok, :2]
    r = np.hypot(t[:, 0], t[:, 1])
    on_axis = r == 0
    t_hat = t / np.where(on_axis, 1.0, r)[:, None]
    radial = ((pred[ok, :2] - t) * t_hat).sum(axis=1)[~on_axis] * 1000.0
    m.update(median_xy_mm=float(np.median(xy)), p95_xy_mm=float(np.percentile(xy, 95)),
             mean_xy_mm=float(np.mean(xy)), median_yaw_deg=float(np.median(yaw)),
             p95_yaw_deg=float(np.percentile(yaw, 95)),
             radial_bias_mm=float(np.mean(radial)) if len(radial) else float("nan"))
    return m


# --- the network's input and the ONNX graph interface -------------------------------------
ONNX_INPUT, ONNX_OUTPUT = "images", "outputs"   # names export_onnx.py gives the graph


def to_nchw(images, response="linear"):
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float32 raw pixels, a fresh writable array; the
    models scale pixels themselves, so this layout change is the whole preprocessing under
    the linear response the networks were trained on (MuJoCo writes linear intensity). Any
    other camera response (RESPONSES) is decoded first, to linear intensity in 8-bit units
    (response_lut): a network fed sRGB values sees every edge's mixed pixels brighter than
    the coverage mixture it learnt, i.e. the edge displaced (issue 16). Anything but a
    (B, H, W, 3) uint8 array is one UserError (check_images): a cast would turn float [0, 1]
    images into near-black ones and the networks would answer on them regardless."""
    a = check_images(images, "network input").transpose(0, 3, 1, 2)
    if response == "linear":
        return a.astype(np.float32)        # bit for bit what the networks always got
    return response_lut(response)[a]


def check_images(images, what="images", size=None):
    """images as an ndarray, refused (one UserError) unless it is (B, H, W, 3) uint8 RGB --
    and (B, size, size, 3) when size is given. Never cast: np.asarray(x, np.uint8) wraps
    or truncates any other dtype into valid-looking pixels (float [0, 1] becomes 0 and 1)
    and every method then answers on a black image. A memory map or a view passes as is."""
    a = np.asarray(images)
    if a.dtype != np.uint8:
        raise UserError(f"{what}: dtype {a.dtype}, expected uint8 RGB (0..255); convert "
                        f"float images with (255 * x).round().astype(np.uint8)")
    if a.ndim != 4 or a.shape[3] != 3 or (size is not None and a.shape[1:3] != (size, size)):
        want = f"(B, {size}, {size}, 3)" if size is not None else "(B, H, W, 3)"
        raise UserError(f"{what}: shape {a.shape}, expected {want} uint8 RGB")
    return a


def response_lut(response):
    """(256,) float32: an 8-bit camera value -> its linear intensity in 8-bit units (0..255,
    unrounded), through RESPONSES[response].decode; a table because a network's input is
    one of 256 values per channel. An unknown response name is a one-line error."""
    if response not in RESPONSES:
        raise UserError(f"unknown camera response {response!r} (choose from {', '.join(RESPONSES)})")
    return (255.0 * RESPONSES[response].decode(np.arange(256, dtype=np.uint8))).astype(np.float32)


def ort_session(path, threads, make_cmd="python export_onnx.py --regime R --head H"):
    """An ONNX Runtime CPU session pinned to `threads` intra-op threads. Lives here, not in
    export_onnx.py, so that predict.py's ONNX path never imports torch (~2 s per call)."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"ONNX model {path} not found: create it with `{make_cmd}`")
    import onnxruntime as ort
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    try:
        return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as e:
        msg = (str(e).strip().splitlines() or [type(e).__name__])[0][:160]
        raise UserError(f"cannot load ONNX model {path} ({msg}): re-create it with `{make_cmd}`")


def load_onnx(path, threads, make="python export_onnx.py --regime R --head H", response="linear"):
    """methods.PREDICTORS loader of predict.py --method onnx: a cube-pose export -> predict(
    batch (B, IMG, IMG, 3) uint8 RGB) -> (B, 3) [x_m, y_m, yaw_rad]. ONNX Runtime only, no
    torch import. `make` (the command that re-creates the file; methods.Predictor.load
    passes the registry's) only words error messages. response: the camera's (RESPONSES;
    --regime's or --camera's), decoded before the network (to_nchw)."""
    response_lut(response)                 # an unknown name refused before any image
    sess = ort_session(path, threads, make)
    ins, outs = sess.get_inputs(), sess.get_outputs()
    if ([i.name for i in ins] != [ONNX_INPUT] or ONNX_OUTPUT not in [o.name for o in outs]
            or list(ins[0].shape[1:]) != [3, IMG, IMG]):
        raise UserError(f"{path} is not a cube-pose export (inputs "
                        f"{[(i.name, i.shape) for i in ins]}; want {ONNX_INPUT!r} "
                        f"(B, 3, {IMG}, {IMG}) -> {ONNX_OUTPUT!r}): re-create it with `{make}`")

    def predict(batch):
        # the graph's own size error is a multi-line ONNX Runtime traceback
        batch = check_images(batch, f"onnx {path} input", IMG)
        out = sess.run([ONNX_OUTPUT], {ONNX_INPUT: to_nchw(batch, response)})[0]
        if out.shape != (len(batch), 4):
            raise UserError(f"{path} returned outputs of shape {out.shape}, expected "
                            f"({len(batch)}, 4): re-create it with `{make}`")
        return outputs_to_pose(out)
    predict.description = f"onnx {path}" + ("" if response == "linear" else f" ({response} decoded)")
    return predict


def ort_outputs(sess, images, batch=256, response="linear"):
    """Raw graph outputs (N, 4) float64 for an image array (N, H, W, 3) uint8, in order;
    response: the camera's, decoded first (to_nchw)."""
    outs = [sess.run([ONNX_OUTPUT], {ONNX_INPUT: to_nchw(images[i:i + batch], response)})[0]
            for i in range(0, len(images), batch)]
    return np.concatenate(outs).astype(np.float64)


# --- run directories -------------------------------------------------------------------------
def run_dir(method, regime, tag=None, runs_dir=None):
    """THE run-directory rule: runs/<method>_<regime>[_<tag>]. method is a registry id
    (cv_sat, cnn_softargmax, ...); tag names a variant of the same method and regime (a
    training seed s1, an ablation row n24k). Every script that writes or reads a run asks here."""
    name = f"{method}_{regime}" + (f"_{tag}" if tag else "")
    return Path(runs_dir or RUNS_DIR) / name


def tracked_run_dir(method, regime, meta):
    """run_dir(method, regime) for a script writing its default (tracked) run from a split
    whose meta.json is `meta`, refused when that split is a quick-start subset (meta
    "quick", fewer val images than the regime's n_val): the tracked run is on the full set,
    and a run on its first images must go to --out (check_claims compares those per image)."""
    reg = get_regime(regime)
    if meta.get("camera") is not None:
        # a set rendered from another camera (gen_dataset.py --camera) is no tracked set:
        # its run would overwrite the scene camera's under the same name
        raise UserError(f"this {regime} set was rendered from another camera (its meta.json "
                        f"records one: gen_dataset.py --camera); the tracked run is on the "
                        f"scene camera's set: write this run elsewhere with --out DIR")
    if meta.get("quick") or int(meta.get("n_val", reg.n_val)) < reg.n_val:
        raise UserError(f"data/{regime} holds the quick-start subset ({meta.get('n_val')} of "
                        f"{reg.n_val} val images); the tracked run is on the full set: render it "
                        f"with `python gen_dataset.py --regime {regime} --workers 2`, or write "
                        f"this run elsewhere with --out DIR")
    return run_dir(method, regime)


def quick_regimes():
    """The regimes whose quick start renders only a sample of Regime.quick_val val images."""
    return [r for r in REGIMES if get_regime(r).quick_val]


QUICK_SEED_ENV = "QUICK_SAMPLE_SEED"     # set it to re-draw a failed check's sample exactly


def quick_sample_seed():
    """The seed of this checkout's quick samples: the checked-out commit's hash (git), so
    that each commit re-checks other images of a large tracked set and a doctored row cannot
    count on never being drawn. QUICK_SAMPLE_SEED overrides it (an integer or a hex string);
    without git and without it, a one-line UserError (the sample must be a stated one)."""
    import subprocess
    given = os.environ.get(QUICK_SEED_ENV, "").strip()
    if given:
        try:
            # a commit hash (hex, as git prints it) gives that commit's sample: its first 16
            # digits, as below; a decimal integer is taken as the seed itself
            return int(given) if given.isdigit() else int(given[:16], 16)
        except ValueError:
            raise UserError(f"{QUICK_SEED_ENV}={given!r}: give an integer or a commit hash")
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        raise UserError(f"the quick sample is drawn from the checked-out commit, and git cannot "
                        f"name it here: set {QUICK_SEED_ENV}=<integer> to choose the sample")
    return int(head[:16], 16)


def quick_sample(n_total, k, salt, seed=None):
    """k distinct indices of range(n_total), sorted, drawn from `seed` (default
    quick_sample_seed()) and `salt` (which set is sampled: two sets drawn from one commit get
    unrelated samples). k >= n_total gives every index."""
    if n_total < 1 or k < 1:
        raise UserError(f"quick_sample: need n_total >= 1 and k >= 1 (got {n_total}, {k})")
    if k >= n_total:
        return np.arange(n_total)
    seed = quick_sample_seed() if seed is None else int(seed)
    import zlib
    rng = np.random.default_rng([seed & (2**63 - 1), zlib.crc32(str(salt).encode())])
    return np.sort(rng.choice(n_total, size=k, replace=False))


def draw_split(reg, seed, split, n):
    """All n draw dicts of one split of Regime reg, in image order (the sequential streams
    need the order; a per-image-stream regime's image i depends on its key alone)."""
    seq = np.random.default_rng([seed, reg.id, SPLITS.index(split)])
    return [_draw_image(reg, seed, split, i, seq, geo=GEOMETRY) for i in range(n)]


def labels_of(draws):
    """The (N, 5) label rows of draw dicts (LABEL_COLUMNS: x, y, sin4yaw, cos4yaw, yaw)."""
    yaw = np.array([d["yaw"] for d in draws])
    xy = np.array([[d["x"], d["y"]] for d in draws]).reshape(len(draws), 2)
    return np.column_stack([xy, yaw_to_target(yaw).reshape(len(draws), 2), yaw])


def quick_salt(regime, seed=0):
    """The salt of a quick subset's sample: the set it is drawn from (regime, data seed)."""
    return f"{regime}/seed{int(seed)}/val"


def quick_rows(meta, n_tracked=None):
    """The rows of the full val set a dataset's val images are (meta.json of gen_dataset.py
    --quick: "quick_indices"), or None for a full set. n_tracked: the full set's size a
    tracked run was scored on; a subset drawn from another size is refused in one line."""
    idx = meta.get("quick_indices")
    if idx is None:
        return None
    if n_tracked is not None and meta.get("quick_of") != n_tracked:
        raise UserError(f"the quick subset was drawn from {meta.get('quick_of')} val images, the "
                        f"tracked run has {n_tracked}: re-render it (gen_dataset.py --quick)")
    return np.asarray(idx, dtype=np.int64)


def image_sha256(images):
    """sha256 (hex) of each image's bytes, in order: what a re-render is compared with."""
    import hashlib
    return [hashlib.sha256(np.ascontiguousarray(im).tobytes()).hexdigest() for im in images]


def val_sha256_path(regime, out_dir=None, seed=0):
    """The tracked per-image sha256 of a quick regime's full val split of data seed `seed`
    (gen_dataset.py); its 16x16 block sums lie beside it (val_blocks_path)."""
    tag = "" if int(seed) == 0 else f"_seed{int(seed)}"
    return Path(out_dir or OUT_DIR) / f"{regime}{tag}_val_sha256.json"


def val_blocks_path(regime, out_dir=None, seed=0):
    """The tracked per-image block sums of the same set (image_block_sums), .npz."""
    p = val_sha256_path(regime, out_dir, seed)
    return p.with_name(p.name.replace("_sha256.json", "_blocks.npz"))


BLOCK_PX = 16      # image_block_sums: side of a block


def image_block_sums(images, block=BLOCK_PX):
    """(N, H/block, W/block, 3) uint16: each block's sum of 8-bit levels per channel (at most
    255 * 256 = 65 280 for 16x16). What a re-render on another CPU is compared with when its
    bytes differ: a few pixels one level off move a block's sum by a few units, a cube drawn
    a quarter pixel elsewhere moves its edge blocks by hundreds."""
    a = np.asarray(images)
    if a.ndim != 4 or a.dtype != np.uint8 or a.shape[1] % block or a.shape[2] % block:
        raise UserError(f"image_block_sums: need (N, H, W, C) uint8 with H, W multiples of "
                        f"{block}, got {a.shape} {a.dtype}")
    n, h, w, c = a.shape
    return a.reshape(n, h // block, block, w // block, block, c).sum(axis=(2, 4), dtype=np.uint32) \
        .astype(np.uint16)


def analysis_parser(doc, out_name, runs=False):
    """The argument parser of an analysis script (out/<out_name>): check_claims.py's tier 2
    recomputes each one as `script --out TMP --no-progress [--data D]` and compares."""
    import argparse
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    if runs:
        ap.add_argument("--runs", type=Path, default=None, help="runs root (default runs/)")
    ap.add_argument("--out", type=Path, default=OUT_DIR / out_name)
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


# --- dataset ---------------------------------------------------------------------------------
def regime_dir(regime, data_dir=None):
    """data/<regime>, or data/robust/<variant> for a robustness variant (regimes.VARIANTS);
    a detection set (regimes.DETECTION_SETS: nocube) is data/<name>, like a regime."""
    root = Path(data_dir or DATA_DIR)
    return root / "robust" / regime if regime in VARIANTS else root / regime


DATASET_CAMERA = "dataset"     # load_split(camera=...): whichever camera the set records


def recorded_camera(meta, where="meta.json"):
    """The camera a dataset was rendered from, as its meta.json records it (gen_dataset.py
    --camera writes `camera`), a CameraSpec; None when it records none: the scene's camera
    (DEFAULT_CAMERA), which every tracked set was rendered from. None rather than
    DEFAULT_CAMERA so that a caller passing it on as `spec` keeps the scene camera's exact
    code path (bit-identical tracked runs)."""
    d = meta.get("camera")
    return None if d is None else camera_from_dict(d, f"{where} camera")


def split_camera_check(meta, camera, where, given_as="--camera"):
    """The check behind load_split(camera=...): the camera the caller will read the images
    through against the one the set was rendered from; one UserError when they differ.
    camera: None (the scene's), a CameraSpec, or DATASET_CAMERA (no check)."""
    if isinstance(camera, str):
        if camera != DATASET_CAMERA:
            raise ValueError(f"load_split camera={camera!r}: a CameraSpec, None or DATASET_CAMERA")
        return
    rec = recorded_camera(meta, where)
    diff = (camera or DEFAULT_CAMERA).differences(rec or DEFAULT_CAMERA)
    if not diff:
        return
    if camera is None:
        raise UserError(f"{where} records camera {json.dumps(meta['camera'])} (gen_dataset.py "
                        f"--camera), and this step reads images through the scene's camera "
                        f"only: score it with a method that takes the set's camera (baseline_v3.py, "
                        f"hybrid.py) or render the set without --camera")
    src = "records none: the scene's" if rec is None else "records it: gen_dataset.py --camera"
    raise UserError(f"{given_as} is not the camera this set was rendered from ({where} {src}): "
                    f"{'; '.join(diff)} (given (set's)); drop {given_as} to use the set's")


def load_split(regime, split, data_dir=None, camera=None):
    """Memory-map one split of a regime or of a robustness variant (val only). Returns
    (images (N, IMG, IMG, 3) uint8, labels (N, 5) float, meta). Raises UserError naming the
    command to run when the data is missing or inconsistent.

    camera: the camera the caller will read the images through, checked against the one the
    set was rendered from (recorded_camera(meta): gen_dataset.py --camera records it, the
    scene's when none is recorded); a difference is one UserError, because a fit through the
    wrong camera answers confidently and wrongly (v3 on a low wide camera's set through the
    scene's: 2.69 mm median instead of 0.12 mm).
      None            the scene's camera (every method that takes no camera: v1, v2, the
                      analyses): a set from another camera is refused
      a CameraSpec    an explicit --camera: refused when it differs from the set's (a
                      calibration-error study calls the fit directly, it never scores a set
                      under a camera it was not rendered from by accident)
      DATASET_CAMERA  whatever the set records, unchecked: the caller takes it from
                      recorded_camera(meta) (v3 and the hybrid when no --camera is given;
                      training, whose network learns whatever camera drew its set)"""
    if regime not in REGIMES and regime not in VARIANTS and regime not in DETECTION_SETS:
        raise UserError(f"unknown regime {regime!r} (choose from {', '.join(REGIMES)}; "
                        f"variants: {', '.join(VARIANTS)}; detection sets: "
                        f"{', '.join(DETECTION_SETS)})")
    if split not in SPLITS:
        raise UserError(f"unknown split {split!r} (choose from {', '.join(SPLITS)})")
    if regime in VARIANTS and split != "val":
        raise UserError(f"variant {regime!r} has a val split only")
    d = regime_dir(regime, data_dir)
    make = (f"python gen_dataset.py --variant {regime}" if regime in VARIANTS
            or regime in DETECTION_SETS else f"python gen_dataset.py --regime {regime}")
    meta_path = d / "meta.json"
    if not meta_path.exists():
        raise UserError(f"no dataset at {d} (meta.json missing): run `{make}`")
    try:
        meta = json.loads(meta_path.read_text())
        n = int(meta[f"n_{split}"])
        size = int(meta["image_size"])
    except (ValueError, KeyError, TypeError) as e:
        raise UserError(f"{meta_path} is corrupt ({e}): rerun `{make}`")
    paths = d / f"{split}_images.npy", d / f"{split}_labels.npy"
    for p in paths:
        if not p.exists():
            raise UserError(f"{p} missing: rerun `{make}`")
    try:
        images = np.load(paths[0], mmap_mode="r")
        labels = np.load(paths[1], mmap_mode="r")
    except (ValueError, OSError) as e:
        raise UserError(f"cannot read {d}/{split}_*.npy ({e}): rerun `{make}`")
    if images.shape != (n, size, size, 3) or images.dtype != np.uint8:
        raise UserError(f"{paths[0]} has shape {images.shape} {images.dtype}, meta.json says "
                        f"({n}, {size}, {size}, 3) uint8: rerun `{make}`")
    if labels.shape != (n, len(LABEL_COLUMNS)):
        raise UserError(f"{paths[1]} has shape {labels.shape}, meta.json says "
                        f"({n}, {len(LABEL_COLUMNS)}): rerun `{make}`")
    if size != IMG or meta.get("label_columns") != LABEL_COLUMNS:
        raise UserError(f"{meta_path}: image size {size} / columns {meta.get('label_columns')} "
                        f"differ from common.py ({IMG}, {LABEL_COLUMNS}): rerun `{make}`")
    split_camera_check(meta, camera, str(meta_path))
    return images, labels, meta


# --- small file helpers ----------------------------------------------------------------------
def atomic_path(path):
    """A temporary sibling of path (same folder, same suffix): write there, then os.replace.
    The suffix is kept so writers that pick a format from it (savefig, np.save) still work."""
    path = Path(path)
    return path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")


def _discard(tmp):
    """Remove a temporary file if it is there; a failure to remove it must not mask the
    error that is being raised."""
    try:
        Path(tmp).unlink(missing_ok=True)
    except OSError:
        pass


@contextlib.contextmanager
def _replacing(path):
    """Yield a temporary sibling of path; rename it onto path when the block ends normally,
    remove it on any exception (Ctrl-C included) and re-raise, an OSError as one UserError
    line. The one mechanism behind atomic_write and atomic_open."""
    path = Path(path)
    tmp = atomic_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        os.replace(tmp, path)
    except BaseException as e:
        _discard(tmp)
        if isinstance(e, OSError):
            raise UserError(f"cannot write {path} ({e.strerror or e})") from None
        raise


def atomic_write(path, write):
    """Call write(tmp_path), then rename tmp_path onto path: a killed run never leaves half
    a file. On ANY exception (a full disk, a UnicodeEncodeError, Ctrl-C) the temporary file
    is removed and the exception re-raised; an OSError (an unwritable destination) becomes
    one UserError line instead of a traceback."""
    with _replacing(path) as tmp:
        write(tmp)


# Text is written as UTF-8; surrogateescape writes a file name that is not valid UTF-8
# (Python holds its undecodable bytes as lone surrogates) back as the bytes it came from.
TEXT_ENCODING = {"encoding": "utf-8", "errors": "surrogateescape"}


@contextlib.contextmanager
def atomic_open(path, mode="w"):
    """`with atomic_open(path) as f:` writes f under a temporary sibling name and renames it
    onto path when the block ends normally; on any exception in the block (or in opening,
    closing, renaming) the temporary file is removed and the exception re-raised, an OSError
    as one UserError line. For writers that stream: memory stays flat, and the destination
    either keeps its old content or holds the complete new one. Text mode is UTF-8 with
    surrogateescape and no newline translation (csv writes its own line ends)."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes ('w' or 'wb'), got mode {mode!r}")
    with _replacing(path) as tmp:
        with open(tmp, mode, **({} if mode == "wb" else {**TEXT_ENCODING, "newline": ""})) as f:
            yield f


def write_text_atomic(path, text):
    atomic_write(path, lambda tmp: tmp.write_text(text, **TEXT_ENCODING))


def write_json_atomic(path, obj):
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


# --- generated README blocks: the text between a pair of marker lines ---------------------------
def replace_block(text, block, where, begin, end):
    """Replace what lies between a pair of markers (the results, ablation, robustness and
    hold-out blocks each have their own); everything else is kept byte for byte."""
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(begin) > text.index(end):
        raise UserError(f"{where} needs exactly one `{begin}` followed by one `{end}` line "
                        f"(found {text.count(begin)} / {text.count(end)}): add them where the "
                        f"block belongs")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return head + begin + "\n" + block.strip("\n") + "\n" + end + tail


def write_readme_block(block, begin, end, path=None):
    """Rewrite one generated block of a doc (default ROOT/README.md; FINDINGS.md holds the
    ablation, robustness and hold-out blocks) in place (temporary name, then renamed); a
    missing doc or missing markers are a UserError."""
    path = Path(path or ROOT / "README.md")
    if not path.exists():
        raise UserError(f"{path} not found: it holds the `{begin}` / `{end}` block")
    write_text_atomic(path, replace_block(path.read_text(), block, path.name, begin, end))


def marked_block(text, begin, end):
    """The text strictly between a pair of markers, stripped of surrounding newlines, or None."""
    if text.count(begin) != 1 or text.count(end) != 1:
        return None
    return text.split(begin, 1)[1].split(end, 1)[0].strip("\n")


def save_figure_atomic(fig, path, dpi=110):
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, bbox_inches="tight"))


def save_npy_atomic(path, arr):
    atomic_write(path, lambda tmp: np.save(tmp, arr))


def save_npz_atomic(path, arrays):
    atomic_write(path, lambda tmp: np.savez_compressed(tmp, **arrays))


def environment_info(threads=None):
    """Versions, thread count and machine, recorded in every metrics JSON."""
    import platform
    info = {"python": platform.python_version(), "numpy": np.__version__,
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
            "cpu": _cpu_model()}
    for mod in ("mujoco", "cv2", "torch", "onnxruntime"):
        if mod in sys.modules:
            info[mod] = getattr(sys.modules[mod], "__version__", "?")
    if threads is not None:
        info["threads"] = int(threads)
    return info


def _cpu_model():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def save_run(run_dir, pred, true, info):
    """Score val predictions with pose_metrics and write the run's preds_val.npy (per-image
    [x, y, yaw], NaN = no detection) and metrics.json. Returns the metrics dict written."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise UserError(f"--out {run_dir} is a file; a run is written into a directory")
    metrics = {**info, **pose_metrics(pred, true)}
    # metrics.json is the run's "complete" marker: drop the old one before touching the rest
    (run_dir / "metrics.json").unlink(missing_ok=True)
    save_npy_atomic(run_dir / "preds_val.npy", np.asarray(pred, dtype=np.float64))
    write_json_atomic(run_dir / "metrics.json", metrics)
    return metrics


def summary_line(name, m):
    """One printed results row, the same for every method."""
    return (f"{name}: detect {100 * m['detect_rate']:.1f} % ({m['n_detected']}/{m['n']}), "
            f"within 5 mm {100 * m['within_5mm']:.2f} %, "
            f"median xy {m['median_xy_mm']:.2f} mm, p95 {m['p95_xy_mm']:.2f} mm, "
            f"median yaw {m['median_yaw_deg']:.2f} deg, p95 {m['p95_yaw_deg']:.2f} deg, "
            f"radial bias {m['radial_bias_mm']:+.2f} mm")


# --- step stamps (reproduce.sh) ---------------------------------------------------------------
# A git clone gives every tracked file the clone's time, so "output newer than input" says
# nothing on a fresh checkout; reproduce.sh decides whether a step is up to date from the
# contents of its inputs instead, recorded when the step last ran (out/step_stamps.json).
_VOLATILE_META = ("render_img_per_s", "render_img_per_s_by_workers", "load_avg_1min_at_start",
                  "env", "workers", "mujoco_gl", "content_sha256", "pbr_llvm_target")


def data_content_sha256(folder):
    """sha256 over the arrays of a dataset folder (every *.npy and *.npz, by name then bytes):
    what the runs were measured on. meta.json's render rates and load average are left out:
    they are measurements of the render, not part of the data."""
    import hashlib
    h = hashlib.sha256()
    for p in sorted([*Path(folder).glob("*.npy"), *Path(folder).glob("*.npz")]):
        h.update(p.name.encode() + b"\0")
        with open(p, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 24), b""):
                h.update(chunk)
    return h.hexdigest()


def _is_dataset_meta(p):
    return p.name == "meta.json" and (p.parent / "val_images.npy").exists()


def _meta_digest(meta_path):
    """A dataset's meta.json stands for its arrays: the content hash gen_dataset.py recorded
    (computed once and recorded now for data made before it did), the size of every array
    file (so a truncated or deleted file is a change, without re-hashing gigabytes), plus the
    meta fields that are definitions (sizes, seeds, the regime record)."""
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError):
        return "<unreadable meta.json>"          # never equal to a recorded digest
    if "content_sha256" not in meta:
        meta["content_sha256"] = data_content_sha256(meta_path.parent)
        write_json_atomic(meta_path, meta)
    sizes = {p.name: p.stat().st_size for p in sorted(meta_path.parent.iterdir())
             if p.suffix in (".npy", ".npz")}
    fixed = {k: v for k, v in meta.items() if k not in _VOLATILE_META}
    return meta["content_sha256"] + json.dumps([sizes, fixed], sort_keys=True)


# The registry is not followed as an input: it names every method, so any entry added there
# would make every step stale (and, with training, retrain every network). A step's command
# carries what the registry decided for it (script, options, regime, tag); what the registry
# changes beyond that is the step's own listed inputs (robustness and holdout list it).
_NOT_FOLLOWED = {"methods.py"}


def _local_imports(path, root):
    """Repo modules a Python file uses: imported anywhere in it (top level or inside a
    function), or named by a "module:function" loader string (methods.Predictor.loader,
    imported by name at run time). A top-level module is its file (name.py); a package's
    module (`import v3.fit`, `from v3.fit import f`, `from v3 import fit`, "v3.fit:f") is
    its file, v3/fit.py, with the package's __init__.py, which Python runs first."""
    import ast
    import re
    try:
        tree = ast.parse(Path(path).read_text())
    except (OSError, SyntaxError):
        return set()
    names = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            names += [a.name for a in n.names]
        elif isinstance(n, ast.ImportFrom) and n.module and not n.level:
            names.append(n.module)
            # `from package import module`: the names may be modules of the package
            names += [f"{n.module}.{a.name}" for a in n.names if a.name != "*"]
        elif isinstance(n, ast.Constant) and isinstance(n.value, str) and \
                re.fullmatch(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*", n.value):
            names.append(n.value.split(":")[0])
    out = set()
    for name in names:
        first, *rest = name.split(".")
        f = Path(root) / (first + ".py")
        if f.exists():
            out.add(f.name)
            continue
        # a package: its __init__.py, then each submodule along the dotted name (a name
        # that is no file is an attribute: the walk stops there)
        folder = Path(root) / first
        while (folder / "__init__.py").exists():
            out.add((folder / "__init__.py").relative_to(root).as_posix())
            if not rest:
                break
            part, rest = rest[0], rest[1:]
            if (folder / f"{part}.py").exists():
                out.add((folder / f"{part}.py").relative_to(root).as_posix())
                break
            folder = folder / part
    return out


def step_inputs(command, inputs, root=ROOT):
    """A step's inputs, completed: the script its command runs and every repo module that
    script (or a listed .py input) uses, transitively -- a hand-written list would miss the
    modules a change actually reaches (common.py, regimes.py, model.py...). methods.py is
    followed only when listed (_NOT_FOLLOWED)."""
    listed = list(inputs)
    py = [w for w in command.split() if w.endswith(".py")][:1] + \
        [i for i in listed if i.endswith(".py")]
    seen, todo = set(), list(py)
    while todo:
        f = todo.pop()
        if f in seen or not (Path(root) / f).exists():
            continue
        seen.add(f)
        todo += sorted(_local_imports(Path(root) / f, root) - seen - _NOT_FOLLOWED)
    return sorted(set(listed) | seen)


def step_digest(command, inputs, root=ROOT):
    """sha256 of a reproduce.sh step: its command and the contents of its inputs
    (step_inputs: the listed ones plus the import closure of its script; a
    data/<regime>/meta.json by its arrays; a folder by every *.json under it). A missing
    input hashes as missing, so it differs from any present one."""
    import hashlib
    h = hashlib.sha256(command.encode() + b"\0")
    for name in step_inputs(command, inputs, root):
        p = Path(root) / name
        h.update(name.encode() + b"\0")
        if p.is_dir():            # a runs/ folder: its reports and the exported models
            for f in sorted([*p.rglob("*.json"), *p.rglob("*.onnx")]):
                h.update(str(f.relative_to(p)).encode() + b"\0" + f.read_bytes())
        elif _is_dataset_meta(p):
            h.update(_meta_digest(p).encode())
        elif p.exists():
            h.update(p.read_bytes())
        else:
            h.update(b"<missing>")
    return h.hexdigest()


def file_sha256(path):
    import hashlib
    p = Path(path)
    return hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None


STEP_STAMPS = OUT_DIR / "step_stamps.json"


def output_digest(path):
    """What a step made: a dataset by its arrays (so a re-render that draws the same images
    is the same output, whatever its meta.json says about render speed), else the bytes."""
    p = Path(path)
    return _meta_digest(p) if _is_dataset_meta(p) else file_sha256(p)


def _stamps(path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}


DATA_STAMPS = DATA_DIR / "step_stamps.json"


def stamps_for(output):
    """Where a step's stamp is kept: beside the data for a step that writes under data/ (a
    render's stamp depends on this machine -- a path-traced set differs per CPU, a quick
    sample per commit -- and data/ is not tracked), else out/step_stamps.json (tracked: a
    fresh clone finds its outputs up to date)."""
    return DATA_STAMPS if str(output).startswith("data/") else STEP_STAMPS


def step_up_to_date(name, command, output, inputs, stamps=STEP_STAMPS, root=ROOT):
    """True when `output` is what step `name` last wrote and its command and inputs have not
    changed since (out/step_stamps.json, written by record_step)."""
    rec = _stamps(stamps).get(name)
    return (rec is not None and (Path(root) / output).exists()
            and rec.get("output") == output_digest(Path(root) / output)
            and rec.get("inputs") == step_digest(command, inputs, root))


def record_step(name, command, output, inputs, stamps=STEP_STAMPS, root=ROOT):
    """Record step `name` as up to date; the file is rewritten only when a stamp moved."""
    all_ = _stamps(stamps)
    if not (Path(root) / output).exists():
        raise UserError(f"step {name!r} finished without writing {output}")
    rec = {"inputs": step_digest(command, inputs, root),
           "output": output_digest(Path(root) / output)}
    if all_.get(name) != rec:
        all_[name] = rec
        write_json_atomic(stamps, dict(sorted(all_.items())))


STEP_TIMES = OUT_DIR / "step_times.json"


def record_time(path, name, seconds, top_level=False):
    """Add one measured wall time to a step-times file ({"machine", "recorded", "steps":
    {name: s}, and top-level totals such as reproduce_no_train_s}); the machine is recorded
    with it, since times compare only within one machine."""
    import datetime
    path = Path(path)
    t = _stamps(path)
    t.pop("provisional", None)          # a measured value replaces every placeholder note
    t["machine"] = f"{_cpu_model()} ({os.cpu_count()} cores)"
    t["recorded"] = datetime.date.today().isoformat()
    if top_level:
        t[name] = round(float(seconds), 1)
    else:
        t.setdefault("steps", {})[name] = round(float(seconds), 1)
    write_json_atomic(path, t)


def expected_seconds(name, default, path=STEP_TIMES):
    """A step's measured wall time from the tracked step-times file, else the registry's guess."""
    try:
        return float(_stamps(path)["steps"][name])
    except (KeyError, TypeError, ValueError):
        return float(default)


def step_cli(argv=None):
    """reproduce.sh's and verify.sh's one entry into the functions above (a traceback there
    would be a shell script's error message):
      check NAME CMD OUT INPUT...   exit 0 when the step is up to date, 1 when not
      record NAME CMD OUT INPUT...  record the step as up to date
      time FILE NAME SECONDS [top]  add a measured time to FILE
      expected NAME DEFAULT         print the step's expected seconds"""
    argv = sys.argv[1:] if argv is None else argv

    def main(_=None):
        if not argv:
            raise UserError("step_cli: give check, record, time or expected")
        verb, rest = argv[0], argv[1:]
        if verb == "check" and len(rest) >= 3:
            sys.exit(0 if step_up_to_date(rest[0], rest[1], rest[2], rest[3:],
                                          stamps_for(rest[2])) else 1)
        if verb == "record" and len(rest) >= 3:
            where = stamps_for(rest[2])
            if where != STEP_STAMPS and rest[0] in _stamps(STEP_STAMPS):
                # a data/ step's stamp kept in out/ before it moved beside the data
                write_json_atomic(STEP_STAMPS, {k: v for k, v in _stamps(STEP_STAMPS).items()
                                                if k != rest[0]})
            return record_step(rest[0], rest[1], rest[2], rest[3:], where, root=ROOT)
        if verb == "time" and len(rest) in (3, 4):
            return record_time(rest[0], rest[1], float(rest[2]), len(rest) == 4)
        if verb == "expected" and len(rest) == 2:
            return print(round(expected_seconds(rest[0], rest[1])))
        raise UserError(f"step_cli: bad arguments {argv!r}")
    run_main(main)


def repo_relative(path):
    """A path as reports record it: relative to the repo when it lies inside (taken as
    written, not resolved: data/ may be a symlink to another checkout's), else absolute."""
    p = Path(os.path.abspath(path))
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)


# --- an earlier commit's version of a module (issue 18: old v3 against new, side by side) ----
def module_at_commit(name, commit, root=ROOT):
    """Import repo module `name` (e.g. "baseline_v3") as a commit held it, under the new
    module name `<name>_<commit[:8]>`, from `git show` written once to
    __pycache__/at_<commit>/ (git-ignored; kept, so that numba's on-disk cache of that copy's
    kernels is reused by the next process instead of compiled cold again; its own imports
    resolve to the current tree). Returns (module, the full commit hash). A commit git
    cannot read (no git, a shallow clone without it) is a one-line UserError."""
    import importlib.util
    import subprocess
    try:
        full = subprocess.run(["git", "rev-parse", "--verify", f"{commit}^{{commit}}"], cwd=root,
                              capture_output=True, text=True, check=True).stdout.strip()
        src = subprocess.run(["git", "show", f"{full}:{name}.py"], cwd=root,
                             capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        why = " ".join(str(getattr(e, "stderr", "") or e).split())
        raise UserError(f"cannot read {name}.py at commit {commit!r} from git ({why}; a shallow "
                        f"clone needs `git fetch --unshallow`)") from None
    alias = f"{name}_{full[:8]}"
    if alias in sys.modules:
        return sys.modules[alias], full
    folder = Path(root) / "__pycache__" / f"at_{full}"
    path = folder / f"{alias}.py"
    if not path.exists() or path.read_text(**TEXT_ENCODING) != src:
        folder.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, src)
    spec = importlib.util.spec_from_file_location(alias, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[alias] = mod
    spec.loader.exec_module(mod)
    return mod, full
