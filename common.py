"""Shared definitions for every step: scene constants, yaw fold, projection, data loading, scoring.

Nothing in this file reads or writes anything on import. Every other script imports its
constants from here instead of retyping them, so that the classical baselines, the networks
and the export checks all agree on one convention and are scored by one function,
`pose_metrics()`. It holds the science only: the machinery every step also uses (atomic
files, step stamps, the generated doc blocks, run_main and process pools, the quick sample)
is in infra/, which imports this file and is never imported by it; the camera's tone
responses are responses.py's.

Conventions (checked by test_common.py, on paper and by rendering):
  * world frame: table plane z = 0, camera `top` at (0, 0, CAM_HEIGHT) looking down -z;
  * image: u (column) grows with +x, v (row) grows with -y; pixel (i, j) is the sample whose
    centre sits at continuous coordinate (j + 0.5, i + 0.5), so the optical axis passes
    through the pixel-index coordinate ((W - 1) / 2, (H - 1) / 2) = (63.5, 63.5) at 128 px;
  * pose: (x, y) of the cube centre in metres, yaw in radians; yaw is only defined modulo
    90 degrees because the cube looks the same after a quarter turn.
"""
import json
import math
import os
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
                     Geometry, UserError, ResponseRefused, draw_image as _draw_image)
# the camera's tone responses (responses.py imports nothing from the repo): the camera
from responses import RESPONSE_NAMES, RESPONSES  # noqa: E402  (description and to_nchw use them)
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


def setup_gl():
    """Default MUJOCO_GL to egl (before importing mujoco): llvmpipe behind EGL needs no display."""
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
ONNX_SCORE = "score"        # its second output, the network's own score (model.peak_score)
INPUT_KEY, RAW_INPUT = "input", "raw"   # export metadata of a raw-input net (train.py --raw-input)


def network_response(raw_input, response, name="this network"):
    """The response a network's input is decoded through: "linear" (none) for a raw-input
    network; else the camera's, which must be a known curve (one-line errors otherwise)."""
    if response not in RESPONSE_NAMES:
        raise UserError(f"unknown camera response {response!r} (choose from {', '.join(RESPONSE_NAMES)})")
    if raw_input or response in RESPONSES:
        return "linear" if raw_input else response
    raise ResponseRefused(f"{name} decodes a known camera response only ({', '.join(RESPONSES)}); "
                    f"for an unknown one ({response!r}) use a network trained on raw pixels "
                    f"(train.py --raw-input), or --method cv-v3 or hybrid, which estimate it")


def to_nchw(images, response="linear"):
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float32 raw pixels, a fresh writable array (the
    models scale pixels themselves). Another camera response (RESPONSES) is decoded first,
    to linear intensity in 8-bit units (response_lut): a network fed sRGB values sees every
    edge's mixed pixels brighter than the coverage mixture it learnt (the pbr renderer gap).
    Anything but (B, H, W, 3) uint8 is one UserError (check_images): never a cast."""
    a = check_images(images, "network input").transpose(0, 3, 1, 2)
    if response == "linear":
        return a.astype(np.float32)        # bit for bit what the networks always got
    return response_lut(response)[a]


def check_images(images, what="images", size=None):
    """images as an ndarray, refused (one UserError) unless (B, H, W, 3) uint8 RGB (B, size,
    size, 3 when size is given). Never cast: a cast turns float [0, 1] into 0 and 1 and every
    method answers on a black image. A memory map or a view passes as is."""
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


def load_onnx(path, threads, make="python export_onnx.py --regime R --head H", response="linear",
              scored=False):
    """predict.py --method onnx's loader: a cube-pose export -> predict(batch (B, IMG, IMG, 3)
    uint8 RGB) -> (B, 3) [x_m, y_m, yaw_rad]; scored: -> (poses, scores (B,)), the graph's own
    ONNX_SCORE output, in the same run. ONNX Runtime only, no torch. `make` words errors.
    response: the camera's, decoded first (to_nchw) unless the export takes raw pixels."""
    network_response(True, response)       # an unknown name refused before loading
    sess = ort_session(path, threads, make)
    raw = sess.get_modelmeta().custom_metadata_map.get(INPUT_KEY) == RAW_INPUT
    response = network_response(raw, response, f"ONNX model {repo_relative(path)}")
    ins, outs = sess.get_inputs(), [o.name for o in sess.get_outputs()]
    if ([i.name for i in ins] != [ONNX_INPUT] or ONNX_OUTPUT not in outs
            or list(ins[0].shape[1:]) != [3, IMG, IMG]):
        raise UserError(f"{path} is not a cube-pose export (inputs "
                        f"{[(i.name, i.shape) for i in ins]}; want {ONNX_INPUT!r} "
                        f"(B, 3, {IMG}, {IMG}) -> {ONNX_OUTPUT!r}): re-create it with `{make}`")
    if scored and ONNX_SCORE not in outs:
        raise UserError(f"{path} has no {ONNX_SCORE!r} output (an older export, or a flat head): "
                        f"re-create it with `{make}`, or pass --verify (v3 scores any answer)")
    names = [ONNX_OUTPUT] + [ONNX_SCORE] * scored

    def predict(batch):
        # the graph's own size error is a multi-line ONNX Runtime traceback
        batch = check_images(batch, f"onnx {path} input", IMG)
        got = sess.run(names, {ONNX_INPUT: to_nchw(batch, response)})
        out = got[0]
        if out.shape != (len(batch), 4) or (scored and got[1].shape != (len(batch),)):
            raise UserError(f"{path} returned outputs of shape {[g.shape for g in got]}, "
                            f"expected ({len(batch)}, 4): re-create it with `{make}`")
        if scored:
            return outputs_to_pose(out), got[1].astype(np.float64)
        return outputs_to_pose(out)
    predict.description = f"onnx {path}" + (" (raw pixels)" if raw else "" if response == "linear"
                                            else f" ({response} decoded)")
    return predict


def load_onnx_scored(path, threads, make="python export_onnx.py --regime R --head H", response="linear"):
    """predict.py --method onnx's scored loader: load_onnx's poses and the graph's own score."""
    return load_onnx(path, threads, make, response, scored=True)


def ort_outputs(sess, images, batch=256, response="linear", output=ONNX_OUTPUT):
    """Raw graph outputs (N, 4) float64 (output ONNX_SCORE: the scores (N,)) for an image
    array (N, H, W, 3) uint8, in order; response: the camera's, decoded first (to_nchw)."""
    outs = [sess.run([output], {ONNX_INPUT: to_nchw(images[i:i + batch], response)})[0]
            for i in range(0, len(images), batch)]
    return np.concatenate(outs).astype(np.float64)


# --- run directories -------------------------------------------------------------------------
def run_dir(method, regime, tag=None, runs_dir=None):
    """THE run-directory rule: runs/<method>_<regime>[_<tag>] (method a registry id, tag a
    variant: seed s1, ablation row n24k). Every script that writes or reads a run asks here."""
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


# the side of a block of the tracked per-image block sums (infra/quick_sample.py's
# image_block_sums): a definition the docs quote, kept with the others here
BLOCK_PX = 16


def analysis_parser(doc, out_name, runs=False):
    """The argument parser of an analysis script (out/<out_name>): tools/check_claims.py's tier 2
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


def summary_line(name, m):
    """One printed results row, the same for every method."""
    return (f"{name}: detect {100 * m['detect_rate']:.1f} % ({m['n_detected']}/{m['n']}), "
            f"within 5 mm {100 * m['within_5mm']:.2f} %, "
            f"median xy {m['median_xy_mm']:.2f} mm, p95 {m['p95_xy_mm']:.2f} mm, "
            f"median yaw {m['median_yaw_deg']:.2f} deg, p95 {m['p95_yaw_deg']:.2f} deg, "
            f"radial bias {m['radial_bias_mm']:+.2f} mm")


def repo_relative(path):
    """A path as reports record it: relative to the repo when inside (as written, not
    resolved: data/ may be a symlink), else absolute."""
    p = Path(os.path.abspath(path))
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(p)
