"""Two pose regressors on one convolutional trunk: a flatten head and a spatial soft-argmax head.

Both map an image batch (B, 3, 128, 128), float32 pixel values in [0, 255], to four numbers
per image: x / XY_RANGE, y / XY_RANGE, sin 4yaw, cos 4yaw (decode with
common.outputs_to_pose). Input scaling (x / 127.5 - 1) happens inside forward(), so the
exported ONNX graph and every caller see the same raw-pixel interface.

Neither head pools globally: global average pooling is translation invariant, and the
location is exactly what we are asked for.

  flat        4 stride-2 blocks -> (B, 128, 8, 8) -> flatten 8192 -> linear 4.  130 452 params.
              No spatial prior: the linear layer must learn what a raster coordinate is.
  softargmax  3 stride-2 blocks -> (B, 64, 16, 16) -> 1x1 conv to K = 16 maps -> spatial
              softmax with a learned temperature -> expected (u, v) per map -> MLP 32-64-4.
              27 109 params. The layer's output is already a coordinate.

The soft-argmax keypoint layer follows Finn et al., "Deep Spatial Autoencoders for Visuomotor
Learning" (ICRA 2016) and Levine et al., "End-to-End Training of Deep Visuomotor Policies"
(JMLR 2016); taking the expectation of a normalised heatmap as a differentiable coordinate
is the DSNT argument of Nibali et al., "Numerical Coordinate Regression with Convolutional
Neural Networks" (2018).

    python model.py          # prints the parameter count of each head
"""
import argparse

import torch
import torch.nn as nn

HEADS = ("flat", "softargmax")


def block(c_in, c_out):
    """conv 3x3 stride 2 (no bias: BatchNorm's shift replaces it) -> BN -> ReLU; halves H, W."""
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride=2, padding=1, bias=False),
                         nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


def trunk(widths):
    return nn.Sequential(*[block(a, b) for a, b in zip(widths[:-1], widths[1:])])


class FlatHead(nn.Module):
    def __init__(self, img=128, widths=(3, 16, 32, 64, 128)):
        super().__init__()
        self.trunk = trunk(widths)
        side = img // 2 ** (len(widths) - 1)
        self.fc = nn.Linear(widths[-1] * side * side, 4)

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

    def forward(self, maps):
        b, k, h, w = maps.shape
        logits = maps.reshape(b, k, h * w) / self.log_temp.exp()  # (B, K, H*W)
        p = torch.softmax(logits, dim=-1)                         # a distribution over pixels
        u = (p * self.grid_u).sum(-1)                             # (B, K)
        v = (p * self.grid_v).sum(-1)                             # (B, K)
        return torch.stack([u, v], dim=-1)                        # (B, K, 2)


class SoftArgmaxHead(nn.Module):
    def __init__(self, img=128, widths=(3, 16, 32, 64), keypoints=16, hidden=64):
        super().__init__()
        self.trunk = trunk(widths)
        side = img // 2 ** (len(widths) - 1)
        self.to_maps = nn.Conv2d(widths[-1], keypoints, 1)
        self.softargmax = SpatialSoftArgmax(side, side)
        self.mlp = nn.Sequential(nn.Linear(2 * keypoints, hidden), nn.ReLU(inplace=True),
                                 nn.Linear(hidden, 4))

    def forward(self, x):                       # x: (B, 3, H, W) raw pixels
        f = self.trunk(x / 127.5 - 1.0)         # (B, 64, 16, 16)
        kp = self.softargmax(self.to_maps(f))   # (B, K, 2)
        return self.mlp(kp.flatten(1))          # (B, 2K) -> (B, 4)


def build_model(head, **kwargs):
    """The one constructor: checkpoints store (head, kwargs) and are rebuilt through here."""
    if head == "flat":
        return FlatHead(**kwargs)
    if head == "softargmax":
        return SoftArgmaxHead(**kwargs)
    raise ValueError(f"unknown head {head!r} (choose from {', '.join(HEADS)})")


def default_args(head):
    """Constructor arguments of the README's runs, written into every checkpoint."""
    return {"flat": {"img": 128, "widths": [3, 16, 32, 64, 128]},
            "softargmax": {"img": 128, "widths": [3, 16, 32, 64], "keypoints": 16,
                           "hidden": 64}}[head]


def n_params(model):
    return sum(p.numel() for p in model.parameters())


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


def main():
    ap = argparse.ArgumentParser(description="print the parameter count of each head")
    ap.parse_args()
    for head in HEADS:
        m = build_model(head, **default_args(head))
        with torch.no_grad():
            out = m.eval()(torch.zeros(2, 3, 128, 128))
        print(f"{head:11s} {n_params(m):7d} params, output {tuple(out.shape)}")


if __name__ == "__main__":
    main()
