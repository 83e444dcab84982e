"""Three pose regressors on one convolutional trunk: a flatten head, a spatial soft-argmax head
and a centre head (the soft-argmax read in a window around an objectness peak).

Each maps an image batch (B, 3, 128, 128), float32 pixel values in [0, 255], to four numbers
per image: x / XY_RANGE, y / XY_RANGE, sin 4yaw, cos 4yaw (decode with
common.outputs_to_pose). Input scaling (x / 127.5 - 1) happens inside forward(), so the
exported ONNX graph and every caller see the same raw-pixel interface.

No head pools globally: global average pooling is translation invariant, and the
location is exactly what we are asked for.

  flat        4 stride-2 blocks -> (B, 128, 8, 8) -> flatten 8192 -> linear 4.  130 452 params.
              No spatial prior: the linear layer must learn what a raster coordinate is.
  softargmax  3 conv blocks -> (B, 64, S, S) -> 1x1 conv to K = 16 maps -> spatial softmax
              with a learned temperature -> expected (u, v) per map -> MLP 32-64-4.
              27 109 params. The layer's output is already a coordinate. The seed recipe's map is
              S = 16 (every block stride 2: one map cell is 8 px = 22 mm on the table);
              map_size = 32 makes the last block stride 1, same parameters, ~2.3x the
              multiply-adds, and a cell of 4 px. coordconv = True appends two fixed
              coordinate channels to the input (Liu et al., "An intriguing failing of
              convolutional neural networks and the CoordConv solution", NeurIPS 2018):
              +288 weights in the first conv.
  centre      the softargmax head (map_size 32 by default) plus a 1x1 conv to one objectness
              map; the keypoint soft-argmax sees only a window of cells around its peak
              (CentreHead, CentreConfig): for cluttered scenes.

Each head's constructor arguments are one dataclass (FlatConfig, SoftArgmaxConfig,
CentreConfig): the defaults are declared there only, a checkpoint stores asdict(config), and
build_model() rebuilds from it. Registering a new head is one entry in HEADS (its module and
its config); a config field declared with metadata=TRAIN_OPTION is at once a train.py option
(train.py derives its head choices and head options from HEADS; train_options() below).

The soft-argmax keypoint layer follows Finn et al., "Deep Spatial Autoencoders for Visuomotor
Learning" (ICRA 2016) and Levine et al., "End-to-End Training of Deep Visuomotor Policies"
(JMLR 2016); taking the expectation of a normalised heatmap as a differentiable coordinate
is the DSNT argument of Nibali et al., "Numerical Coordinate Regression with Convolutional
Neural Networks" (2018).

    python model.py          # prints the parameter count of each head
"""
import argparse
import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np
import torch
import torch.nn as nn

from common import XY_RANGE, check_images, response_lut, to_nchw

# metadata of a head-config field that train.py offers as an option (--map-size etc.): the
# option's default is "unset" (None), which leaves the head's own default; the field's type
# must be one of TRAIN_OPTION_TYPES (a bool becomes --name / --no-name)
TRAIN_OPTION = {"train_option": True}
TRAIN_OPTION_TYPES = (bool, int, float, str)


@dataclass
class FlatConfig:
    img: int = 128
    """input side in pixels (square images)"""
    widths: tuple = (3, 16, 32, 64, 128)
    """channels in, then out of each stride-2 conv block"""


@dataclass
class SoftArgmaxConfig:
    img: int = 128
    """input side in pixels (square images)"""
    widths: tuple = (3, 16, 32, 64)
    """channels in, then out of each conv block"""
    keypoints: int = field(default=16, metadata=TRAIN_OPTION)
    """K: number of soft-argmax maps, each read as one expected (u, v)"""
    hidden: int = 64
    """width of the MLP that turns the 2K coordinates into the 4 outputs"""
    map_size: int = field(default=16, metadata=TRAIN_OPTION)
    """side of the keypoint maps; the trailing blocks run at stride 1 until the maps have it"""
    coordconv: bool = field(default=False, metadata=TRAIN_OPTION)
    """append fixed u, v coordinate channels to the input image"""


def block(c_in, c_out, stride=2):
    """conv 3x3 (no bias: BatchNorm's shift replaces it) -> BN -> ReLU; stride 2 halves H, W."""
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False),
                         nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


def trunk(widths, strides=None):
    strides = strides or [2] * (len(widths) - 1)
    return nn.Sequential(*[block(a, b, s) for a, b, s in zip(widths[:-1], widths[1:], strides)])


def coord_grid(h, w):
    """(1, 2, H, W) fixed u, v in [-1, 1] at pixel centres (u left->right, v top->bottom)."""
    v, u = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    return torch.stack([u, v])[None]


class FlatHead(nn.Module):
    """4 stride-2 blocks, then one linear layer over the flattened (B, 128, 8, 8) features.
    The original design's baseline head: no spatial prior, the linear layer must learn coordinates."""

    def __init__(self, cfg: FlatConfig):
        super().__init__()
        self.trunk = trunk(cfg.widths)
        side = cfg.img // 2 ** (len(cfg.widths) - 1)
        self.fc = nn.Linear(cfg.widths[-1] * side * side, 4)

    def forward(self, x):                      # x: (B, 3, H, W) raw pixels
        f = self.trunk(x / 127.5 - 1.0)        # (B, 128, 8, 8)
        return self.fc(f.flatten(1))           # (B, 8192) -> (B, 4)


class SpatialSoftArgmax(nn.Module):
    """(B, K, H, W) maps -> (B, K, 2) expected (u, v) in [-1, 1]; u left->right, v top->bottom."""

    def __init__(self, h, w):
        super().__init__()
        # temperature stored as its log: exp keeps it positive with no constraint to enforce
        self.log_temp = nn.Parameter(torch.zeros(()))
        v, u = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
        # fixed grids are buffers: they move with .to() and are saved, but are never trained
        self.register_buffer("grid_u", u.reshape(1, 1, h * w))   # (1, 1, H*W)
        self.register_buffer("grid_v", v.reshape(1, 1, h * w))   # (1, 1, H*W)
        self.side = h                                             # square maps (the heads')

    def forward(self, maps):
        return self.read(maps)[0]

    def read(self, maps):
        """((B, K, 2) expected (u, v), (B, K, H*W) the softmax they are the mean of)."""
        b, k, h, w = maps.shape
        logits = maps.reshape(b, k, h * w) / self.log_temp.exp()  # (B, K, H*W)
        p = torch.softmax(logits, dim=-1)                         # a distribution over pixels
        u = (p * self.grid_u).sum(-1)                             # (B, K)
        v = (p * self.grid_v).sum(-1)                             # (B, K)
        return torch.stack([u, v], dim=-1), p                     # (B, K, 2)

    def peak_mass(self, kp, p, radius):
        """(B, K) the softmax mass p within `radius` map cells of each map's soft-argmax kp,
        the window's edge a linear ramp one cell wide (weight 1 at radius - 1/2, 0 at radius +
        1/2). A hard edge made the score step wherever the soft-argmax crossed a cell, so
        PyTorch and ONNX Runtime, whose last bits differ, gave a score 0.016 apart on one hard
        val image of the seed-recipe net; the ramp makes it continuous in kp."""
        cell = 2.0 / (self.side - 1)                              # grid step, [-1, 1] units
        d = torch.sqrt((self.grid_u - kp[..., :1]) ** 2 + (self.grid_v - kp[..., 1:]) ** 2) / cell
        return (p * (radius + 0.5 - d).clamp(0.0, 1.0)).sum(-1)


PEAK_RADIUS = 2.0     # cells: peak_score's peak mass is the softmax within this of the
                      # soft-argmax (4 px on the 32-cell maps both deployed nets have)


def peak_score(maps, cells, mass):
    """A network's own score that a cube is there, in [0, 1]: the logistic of the mean over
    the K keypoint maps of log-mean-exp(map) + log(peak mass). log-mean-exp is the map's raw
    values' soft maximum (logsumexp - log cells; 0 on a flat map): how strongly it fires;
    the peak mass (mass, (B, K): its softmax within PEAK_RADIUS cells of its soft-argmax)
    how much of it fires at one place. A keypoint map is trained to peak on one part of the
    cube; noise makes every cell fire (a high soft maximum, little mass at the peak), a
    distractor a weaker peak. Read on train, 1 000 images a set (AUC of field train against
    nocube train for the field net, of hard train against nocube train for the hard net,
    which never saw a distractor; and the share of those positives scoring under a uniform
    noise image): the field net's peak mass alone 0.61-0.86 (radius 1-3 cells), 1 -
    normalised entropy 0.63, its objectness logit 0.988, the maps' mean highest value 0.994
    (noise under 0.4 % of the positives), log-mean-exp alone 0.997 (noise under 90 %), this
    0.997 (0.1 %); the hard net's 0.969 (1.3 %), 0.982 (45 %) and this 0.990 (0 %). The
    radius was the one tried with the sum. cells: S^2, a Python int from the config (the
    ONNX graph keeps a constant)."""
    lme = torch.logsumexp(maps.flatten(2), -1) - math.log(cells)
    return torch.sigmoid((lme + torch.log(mass.clamp_min(1e-6))).mean(1))


class Scored(nn.Module):
    """A head whose forward returns (outputs, score) (its scored()): the graph that
    export_onnx.py exports, with the score as a second output."""

    def __init__(self, head):
        super().__init__()
        self.head = head

    def forward(self, x):
        return self.head.scored(x)


class SoftArgmaxHead(nn.Module):
    """Conv trunk -> K keypoint maps -> spatial soft-argmax -> MLP to the 4 outputs.
    Finn et al. 2016 / Levine et al. 2016 (spatial softmax), Nibali et al. 2018 (DSNT)."""

    def __init__(self, cfg: SoftArgmaxConfig):
        super().__init__()
        n_blocks = len(cfg.widths) - 1
        n_down = int(round(math.log2(cfg.img / cfg.map_size)))
        if cfg.img != cfg.map_size * 2 ** n_down or not 0 <= n_down <= n_blocks:
            raise ValueError(f"map_size {cfg.map_size} is not img / 2^k with k <= {n_blocks}")
        # the stride-1 blocks come last, so the early layers still work on a cheap,
        # downsampled image and only the final features are kept at the finer grid
        strides = [2] * n_down + [1] * (n_blocks - n_down)
        c_in = cfg.widths[0] + (2 if cfg.coordconv else 0)
        self.trunk = trunk((c_in, *cfg.widths[1:]), strides)
        if cfg.coordconv:
            self.register_buffer("coords", coord_grid(cfg.img, cfg.img))  # (1, 2, H, W)
        self.coordconv = cfg.coordconv
        self.to_maps = nn.Conv2d(cfg.widths[-1], cfg.keypoints, 1)
        self.softargmax = SpatialSoftArgmax(cfg.map_size, cfg.map_size)
        self.cells = cfg.map_size ** 2          # peak_score's S^2
        self.mlp = nn.Sequential(nn.Linear(2 * cfg.keypoints, cfg.hidden), nn.ReLU(inplace=True),
                                 nn.Linear(cfg.hidden, 4))

    def _features(self, x):                     # x: (B, 3, H, W) raw pixels
        x = x / 127.5 - 1.0
        if self.coordconv:
            x = torch.cat([x, self.coords.expand(x.shape[0], -1, -1, -1)], 1)  # (B, 5, H, W)
        return self.trunk(x)                    # (B, C, S, S)

    def forward(self, x):                       # x: (B, 3, H, W) raw pixels
        return self.scored(x)[0]

    def scored(self, x):
        """(outputs (B, 4), score (B,)): forward's outputs, by the same ops, and the
        network's own score (peak_score of its keypoint maps)."""
        maps = self.to_maps(self._features(x))  # (B, K, S, S)
        kp, p = self.softargmax.read(maps)      # (B, K, 2), (B, K, S*S)
        mass = self.softargmax.peak_mass(kp, p, PEAK_RADIUS)
        return self.mlp(kp.flatten(1)), peak_score(maps, self.cells, mass)   # (B, 2K) -> (B, 4)


@dataclass
class CentreConfig(SoftArgmaxConfig):
    map_size: int = field(default=32, metadata=TRAIN_OPTION)
    """side of the keypoint and objectness maps (4 px per cell at 32)"""
    window: int = 5
    """half-side, in map cells, of the window around the objectness peak that the
    keypoint soft-argmax may look at (5 cells = 20 px = 54 mm on the table)"""
    peak_jitter: int = 1
    """training only: the window is centred on the true cell moved by up to this many cells,
    so the keypoints learn to tolerate a peak that is one cell off at test time"""
    peak_weight: float = 0.1
    """weight of the objectness cross-entropy beside the pose loss"""


class CentreHead(SoftArgmaxHead):
    """Localise first, then read the pose: for cluttered scenes.

    A spatial softmax over the whole image takes its expectation over every salient object,
    so a saturated distractor drags every keypoint toward itself. This head adds one
    objectness map trained as a classification over map cells (cross-entropy against a
    Gaussian around the cell holding the true centre, the CenterNet recipe of Zhou et al.,
    "Objects as Points", 2019), and lets the keypoint softmax see only a window of
    (2 window + 1)^2 cells around its peak. The argmax and the window are fixed-shape tensor
    ops (ArgMax, integer division, comparisons, Where), so the ONNX graph keeps them.
    Outputs are the same 4 numbers as every head."""

    def __init__(self, cfg: CentreConfig):
        super().__init__(cfg)
        self.cfg = cfg
        s = cfg.map_size
        self.to_peak = nn.Conv2d(cfg.widths[-1], 1, 1)
        rows, cols = torch.meshgrid(torch.arange(s), torch.arange(s), indexing="ij")
        self.register_buffer("cell_row", rows.reshape(1, 1, s * s).float())   # (1, 1, S*S)
        self.register_buffer("cell_col", cols.reshape(1, 1, s * s).float())   # (1, 1, S*S)

    def _pose(self, f, peak_row, peak_col, maps=None, read=False):
        """The 4 outputs; read: (outputs, keypoints, their windowed softmax)."""
        b, s = f.shape[0], self.cfg.map_size
        maps = self.to_maps(f) if maps is None else maps        # (B, K, S, S)
        k = maps.shape[1]
        near = ((self.cell_row - peak_row[:, None, None]).abs() <= self.cfg.window) & \
               ((self.cell_col - peak_col[:, None, None]).abs() <= self.cfg.window)  # (B, 1, S*S)
        # a large finite negative, not -inf: a softmax row of all -inf would be NaN
        logits = maps.reshape(b, k, s * s).masked_fill(~near, -1e4)  # (B, K, S*S)
        kp, p = self.softargmax.read(logits.reshape(b, k, s, s))  # (B, K, 2)
        out = self.mlp(kp.flatten(1))                            # (B, 2K) -> (B, 4)
        return (out, kp, p) if read else out

    def peak_logits(self, f):
        return self.to_peak(f).flatten(1)                        # (B, S*S)

    def forward(self, x):                                        # x: (B, 3, H, W) raw pixels
        return self.scored(x)[0]

    def scored(self, x):
        """(outputs, score) as SoftArgmaxHead.scored: the soft maximum of the keypoint maps
        before the window, the peak mass of the windowed softmax the pose is read from."""
        f = self._features(x)
        idx = self.peak_logits(f).argmax(1)                      # (B,) flat cell index
        s = self.cfg.map_size
        maps = self.to_maps(f)
        out, kp, p = self._pose(f, torch.div(idx, s, rounding_mode="floor").float(),
                                torch.remainder(idx, s).float(), maps, read=True)
        return out, peak_score(maps, self.cells, self.softargmax.peak_mass(kp, p, PEAK_RADIUS))

    def true_cells(self, target):
        """(B, 2) continuous (row, col) map-cell coordinates of the true cube centre, from the
        normalised target [x/R, y/R, ...] through the camera model of common.py."""
        from common import XY_RANGE, px_per_m, principal_point
        s = self.cfg.map_size
        stride = self.cfg.img / s
        c, k = principal_point(self.cfg.img), px_per_m(self.cfg.img) * XY_RANGE
        u = c + target[:, 0] * k                                 # pixel-index coordinates
        v = c - target[:, 1] * k
        # cell j spans pixels [stride*j - 0.5, stride*(j+1) - 0.5): its centre is at
        # stride*j + (stride - 1)/2
        return torch.stack([(v - (stride - 1) / 2) / stride, (u - (stride - 1) / 2) / stride], 1)

    def train_loss(self, x, target, pose_loss, generator=None):
        """Pose loss with the window on the (jittered) true cell, plus the objectness CE."""
        f = self._features(x)
        s, b = self.cfg.map_size, x.shape[0]
        cells = self.true_cells(target.float())                  # (B, 2)
        centre = cells.round().clamp(0, s - 1)
        j = self.cfg.peak_jitter
        if j:
            centre = (centre + torch.randint(-j, j + 1, centre.shape, generator=generator)).clamp(0, s - 1)
        out = self._pose(f, centre[:, 0], centre[:, 1])
        d2 = (self.cell_row[0, 0] - cells[:, :1]) ** 2 + (self.cell_col[0, 0] - cells[:, 1:]) ** 2
        soft = torch.softmax(-d2 / 2.0, dim=1)                   # (B, S*S), Gaussian sigma 1 cell
        ce = -(soft * torch.log_softmax(self.peak_logits(f).float(), 1)).sum(1).mean()
        return pose_loss(out.float(), target) + self.cfg.peak_weight * ce


# The one registry of heads: name -> (module, its config). Everything else reads this.
HEADS = {"flat": (FlatHead, FlatConfig), "softargmax": (SoftArgmaxHead, SoftArgmaxConfig),
         "centre": (CentreHead, CentreConfig)}


def train_options():
    """{field name: (type, field doc, {head: its default})} of every head-config field marked
    TRAIN_OPTION, in HEADS order: the head options train.py offers. A field whose type is not
    one of TRAIN_OPTION_TYPES, or that two heads declare with different types, is an error."""
    out = {}
    for head, (_, cls) in HEADS.items():
        docs = field_docs(cls)
        for f in fields(cls):
            if not f.metadata.get("train_option"):
                continue
            if f.type not in TRAIN_OPTION_TYPES:
                raise TypeError(f"model.py: {cls.__name__}.{f.name} is marked TRAIN_OPTION but "
                                f"has type {getattr(f.type, '__name__', f.type)}; a train.py "
                                f"option must be one of "
                                f"{', '.join(t.__name__ for t in TRAIN_OPTION_TYPES)}")
            kind, doc, defaults = out.setdefault(f.name, (f.type, docs.get(f.name, ""), {}))
            if kind is not f.type:
                raise TypeError(f"model.py: head option {f.name!r} is {kind.__name__} in one "
                                f"head and {f.type.__name__} in {cls.__name__}")
            defaults[head] = f.default
    return out


def field_docs(cls):
    """Each dataclass field's doc line: the string literal right under it in the class body
    (base classes first, so a subclass's own line wins)."""
    import ast
    import inspect
    docs = {}
    for c in reversed(cls.__mro__):
        if not hasattr(c, "__dataclass_fields__"):
            continue
        body = ast.parse(inspect.getsource(c)).body[0].body
        for a, b in zip(body, body[1:]):
            if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and \
                    isinstance(b.value, ast.Constant):
                docs[a.target.id] = b.value.value
    return docs


def head_config(head, **kwargs):
    """The head's config with kwargs over its defaults; unknown names are an error."""
    if head not in HEADS:
        raise ValueError(f"unknown head {head!r} (choose from {', '.join(HEADS)})")
    cls = HEADS[head][1]
    names = {f.name for f in fields(cls)}
    bad = sorted(set(kwargs) - names)
    if bad:
        raise ValueError(f"head {head!r} has no option(s) {', '.join(bad)}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in kwargs.items()}
    return cls(**kwargs)


def model_args(head, **kwargs):
    """JSON-able constructor arguments (what a checkpoint stores) for head with overrides."""
    return {k: list(v) if isinstance(v, tuple) else v
            for k, v in asdict(head_config(head, **kwargs)).items()}


def build_model(head, **kwargs):
    """The one constructor: checkpoints store (head, model_args) and are rebuilt through here.
    Arguments a checkpoint does not name take the config's defaults, so runs saved before an
    option existed rebuild as they were trained."""
    cfg = head_config(head, **kwargs)
    return HEADS[head][0](cfg)


def n_params(model):
    return sum(p.numel() for p in model.parameters())


def to_target(labels):
    """Label rows -> the normalised regression target [x/R, y/R, sin4yaw, cos4yaw]."""
    t = np.asarray(labels, dtype=np.float32)[:, :4].copy()
    t[:, :2] /= XY_RANGE
    return torch.from_numpy(t)


# --- inference helpers: every consumer of a trained model uses these ----------------------
def to_input(images, channels_last=False, response="linear"):
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float32 tensor of linear pixel values in 8-bit units
    (the raw pixels under a linear response). channels_last keeps
    the image's own HWC byte order as the tensor's memory layout (a permuted view, no copy
    before the float conversion), which is the layout the channels_last kernels want.
    response: the camera's (responses.RESPONSES; a regime's is regimes.Regime.response),
    decoded to linear intensity first (common.to_nchw): training and every consumer decode
    alike, so a network always sees linear intensity, whatever camera drew its images."""
    if channels_last:
        images = check_images(images, "network input")   # as to_nchw: refused, never cast
        if response != "linear":                # (B, H, W, 3) float32 looked up, then the view
            t = torch.from_numpy(response_lut(response)[np.asarray(images, dtype=np.uint8)])
            return t.permute(0, 3, 1, 2)        # (B, 3, H, W), strides of channels_last
        t = torch.from_numpy(np.array(images, dtype=np.uint8))  # (B, H, W, 3), own copy
        return t.permute(0, 3, 1, 2).float()    # (B, 3, H, W), strides of channels_last
    return torch.from_numpy(to_nchw(images, response))


@torch.no_grad()
def predict_outputs(model, images, batch=256, channels_last=False, response="linear"):
    """Raw network outputs (N, 4) float64 for an image array, in order, eval mode;
    response as in to_input."""
    model.eval()
    outs = [model(to_input(images[i:i + batch], channels_last, response)).numpy()
            for i in range(0, len(images), batch)]
    return np.concatenate(outs).astype(np.float64)


@torch.no_grad()
def predict_scores(model, images, batch=256, response="linear"):
    """The network's own scores (N,) float64 (its scored(), model.peak_score), in order,
    eval mode; response as in to_input."""
    model.eval()
    outs = [model.scored(to_input(images[i:i + batch], response=response))[1].numpy()
            for i in range(0, len(images), batch)]
    return np.concatenate(outs).astype(np.float64)


def load_checkpoint(path):
    """Rebuild a model from final.pt. weights_only=True: a checkpoint is data, never code."""
    from pathlib import Path
    from common import UserError
    path = Path(path)
    if not path.exists():
        raise UserError(f"checkpoint {path} not found: train it with `python train.py "
                        f"--regime R --head H` (or use a tracked run under runs/)")
    import pickle
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        # weights_only=True refuses anything but tensors and plain containers; a file that
        # needs more would run code on load, so it is refused, not retried unsafely
        raise UserError(f"refusing checkpoint {path}: it holds pickled Python objects that "
                        f"torch.load(weights_only=True) will not run ({type(e).__name__}); a "
                        f"checkpoint must be plain tensors and containers") from None
    except Exception as e:  # truncation, not a zip, not a torch file
        msg = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise UserError(f"cannot load checkpoint {path} (corrupt or not a checkpoint: "
                        f"{msg[:160]})")
    try:
        model = build_model(ck["head"], **ck["model_args"])
        model.load_state_dict(ck["state_dict"])
    except Exception as e:  # wrong keys or shapes: a file from something else
        msg = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise UserError(f"cannot load checkpoint {path}: not a train.py checkpoint "
                        f"({msg[:160]})")
    model.eval()
    return model, ck


def load_torch(path, threads, make="python train.py --recipe KEY", response="linear",
               scored=False):
    """methods.PREDICTORS loader of predict.py --method torch: final.pt -> predict(batch
    (B, IMG, IMG, 3) uint8 RGB) -> (B, 3) [x_m, y_m, yaw_rad]. `make` (the command that
    re-creates the file; methods.Predictor.load passes the registry's) only words errors.
    response: the camera's (responses.RESPONSES), decoded before the network (to_nchw)
    unless the checkpoint takes raw pixels (common.network_response).
    scored: predict(batch) -> (poses, scores (B,)), the network's own (load_torch_scored)."""
    from common import IMG, UserError, network_response, outputs_to_pose, repo_relative
    network_response(True, response)       # an unknown name refused before loading
    torch.set_num_threads(threads)
    try:
        model, ck = load_checkpoint(path)      # torch.load(weights_only=True)
    except UserError as e:
        raise UserError(f"{e}; re-create it with `{make}`") from None
    raw = bool(ck.get("config", {}).get("raw_input"))
    response = network_response(raw, response, f"checkpoint {repo_relative(path)}")
    img = ck.get("model_args", {}).get("img", IMG)
    if img != IMG:
        raise UserError(f"checkpoint {path} was built for {img} px images, expected {IMG}")

    if scored and not hasattr(model, "scored"):
        raise UserError(f"checkpoint {path} holds a {ck['head']!r} head, which has no score of "
                        f"its own: pass --verify (v3's verification scores its answers)")

    def predict(batch):
        with torch.inference_mode():
            x = torch.from_numpy(to_nchw(batch, response))
            if scored:
                out, score = model.scored(x)
                return outputs_to_pose(out.numpy()), score.numpy().astype(np.float64)
            return outputs_to_pose(model(x).numpy())
    predict.description = f"torch {path}" + (" (raw pixels)" if raw else "" if response == "linear"
                                             else f" ({response} decoded)")
    return predict


def load_torch_scored(path, threads, make="python train.py --recipe KEY", response="linear"):
    """predict.py --method torch's scored loader: load_torch's poses and the network's own
    score (scored(), model.peak_score): what the ONNX graph's score output computes."""
    return load_torch(path, threads, make, response, scored=True)


def main():
    ap = argparse.ArgumentParser(description="print the parameter count of each head")
    ap.parse_args()
    for head in HEADS:
        m = build_model(head)
        with torch.no_grad():
            out = m.eval()(torch.zeros(2, 3, 128, 128))
        print(f"{head:11s} {n_params(m):7d} params, output {tuple(out.shape)}")


if __name__ == "__main__":
    main()
