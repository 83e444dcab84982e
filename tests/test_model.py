"""Tier 1: the network heads and the training options, at tiny size.

Checks that each option does what its name says: the 32 x 32 head has the seed recipe's parameter
count and 32 x 32 maps; CoordConv adds exactly its 2 x 16 x 9 weights; channels_last and
the default layout give the same outputs (forward, and after identical training steps);
bf16 autocast stays near fp32; the centre head's window really hides a distractor's
keypoint evidence; every head round-trips through its checkpoint arguments and through ONNX.
"""
import numpy as np
import pytest
import torch

from common import XY_RANGE, world_to_pixel
from conftest import run_script
from model import (HEADS, build_model, model_args, n_params, predict_outputs, to_input)


def rand_images(n, seed=0):
    return np.random.default_rng(seed).integers(0, 256, size=(n, 128, 128, 3), dtype=np.uint8)


def test_param_counts_on_paper():
    # the original design's counts (README), and the options' arithmetic: stride changes no
    # weight count;
    # CoordConv adds 2 input channels x 16 filters x 3 x 3 to the first conv
    assert n_params(build_model("flat")) == 130452
    assert n_params(build_model("softargmax")) == 27109
    assert n_params(build_model("softargmax", map_size=32)) == 27109
    assert n_params(build_model("softargmax", coordconv=True)) == 27109 + 2 * 16 * 9
    # the centre head adds one 1x1 conv: 64 weights + 1 bias
    assert n_params(build_model("centre")) == 27109 + 65


@pytest.mark.parametrize("map_size", [16, 32])
def test_keypoint_map_side(map_size):
    m = build_model("softargmax", map_size=map_size).eval()
    f = m.trunk(torch.zeros(1, 3, 128, 128))
    assert tuple(f.shape) == (1, 64, map_size, map_size)


def test_bad_map_size_is_refused():
    with pytest.raises(ValueError):
        build_model("softargmax", map_size=24)
    with pytest.raises(ValueError):
        build_model("flat", map_size=32)


@pytest.mark.parametrize("head, kw", [("softargmax", {}), ("softargmax", {"map_size": 32}),
                                      ("centre", {}), ("flat", {})])
def test_channels_last_matches_default_layout(head, kw):
    torch.manual_seed(0)
    a = build_model(head, **kw)
    b = build_model(head, **kw)
    b.load_state_dict(a.state_dict())
    b = b.to(memory_format=torch.channels_last)
    imgs = rand_images(8)
    # forward in eval mode
    oa = predict_outputs(a, imgs)
    ob = predict_outputs(b, imgs, channels_last=True)
    assert np.abs(oa - ob).max() < 1e-5
    # and after three identical SGD steps in train mode (BN batch statistics, backward)
    y = torch.randn(8, 4) * 0.3
    for model, cl in ((a, False), (b, True)):
        opt = torch.optim.SGD(model.parameters(), lr=0.01)
        model.train()
        torch.manual_seed(1)
        for _ in range(3):
            out = model(to_input(imgs, cl))
            loss = ((out - y) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    oa, ob = predict_outputs(a, imgs), predict_outputs(b, imgs, channels_last=True)
    assert np.abs(oa - ob).max() < 1e-5


def test_channels_last_input_is_a_view_of_the_hwc_bytes():
    x = to_input(rand_images(2), channels_last=True)
    assert x.shape == (2, 3, 128, 128) and x.is_contiguous(memory_format=torch.channels_last)
    assert torch.equal(x, to_input(rand_images(2)))


def test_bf16_autocast_stays_near_fp32():
    """bf16 autocast on the tracked deployed net, on 128 hard val images: measured here at
    0.12 mm median and 0.29 mm max xy difference from fp32 (why train.py scores and every
    export runs in fp32); bounds at 1.5x those."""
    from common import RUNS_DIR, load_split, outputs_to_pose
    from model import load_checkpoint
    ck = RUNS_DIR / "cnn_softargmax_hard_deploy" / "final.pt"
    try:
        images, _, _ = load_split("hard", "val")
    except Exception:
        pytest.skip("data/hard missing (verify.sh generates it before tier 1)")
    m, _ = load_checkpoint(ck)
    x = to_input(np.asarray(images[:128]))
    with torch.no_grad():
        ref = outputs_to_pose(m(x).double().numpy())
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = outputs_to_pose(m(x).float().double().numpy())
    d = np.hypot(*(ref[:, :2] - low[:, :2]).T) * 1000
    assert np.median(d) < 0.18 and d.max() < 0.45 and d.max() > 0


def test_checkpoint_args_round_trip():
    for head in HEADS:
        args = model_args(head)
        m = build_model(head, **args)
        assert model_args(head, **args) == args and n_params(m) > 0


def centre_with_known_peak(peak_cell, window=5):
    """A centre head whose objectness map is forced to peak at peak_cell (row, col)."""
    torch.manual_seed(0)
    m = build_model("centre", window=window).eval()
    s = m.cfg.map_size
    with torch.no_grad():
        m.to_peak.weight.zero_()
        m.to_peak.bias.zero_()
    bump = torch.zeros(1, 1, s, s)
    bump[0, 0, peak_cell[0], peak_cell[1]] = 10.0
    m.to_peak.register_forward_hook(lambda mod, inp, out: out + bump)
    return m


def test_centre_window_hides_what_lies_outside_it():
    # two images identical inside the window around the peak, different far outside it:
    # the centre head must give identical outputs (the softmax never sees the outside)
    m = centre_with_known_peak((8, 8))
    a = rand_images(1, seed=3)
    b = a.copy()
    b[0, 100:, 100:] = 255 - b[0, 100:, 100:]   # cells >= 25, far beyond 8 + 5 (+ receptive field)
    assert np.array_equal(predict_outputs(m, a), predict_outputs(m, b))
    # the same weights with a window covering the whole map do see the change
    wide = centre_with_known_peak((8, 8), window=40)
    assert np.abs(predict_outputs(wide, a) - predict_outputs(wide, b)).max() > 1e-6


def test_centre_true_cells_on_paper():
    # the cube at the optical axis sits between the two middle cells (15.5, 15.5); at
    # x = +XY_RANGE it is at pixel u = 63.5 + 0.075 * 367.9 = 91.09, i.e. cell (91.09 - 1.5) / 4
    m = build_model("centre")
    t = torch.tensor([[0.0, 0.0, 0, 1], [1.0, 0.0, 0, 1], [0.0, -1.0, 0, 1]])
    cells = m.true_cells(t).numpy()
    u, _ = world_to_pixel(XY_RANGE, 0.0)
    _, v = world_to_pixel(0.0, -XY_RANGE)
    assert np.allclose(cells[0], [15.5, 15.5])
    assert np.allclose(cells[1], [15.5, (u - 1.5) / 4]) and abs(u - 91.09) < 0.01
    assert np.allclose(cells[2], [(v - 1.5) / 4, 15.5])


def test_centre_train_loss_lowers_both_terms():
    torch.manual_seed(0)
    m = build_model("centre")
    imgs = to_input(rand_images(16))
    y = torch.rand(16, 4) * 2 - 1
    opt = torch.optim.AdamW(m.parameters(), lr=3e-3)
    loss_fn = torch.nn.SmoothL1Loss(beta=0.1)

    def terms():
        # the two terms train_loss adds, measured separately at the window on the true cell
        with torch.no_grad():
            f = m._features(imgs)
            cells = m.true_cells(y)
            c = cells.round().clamp(0, m.cfg.map_size - 1)
            pose = loss_fn(m._pose(f, c[:, 0], c[:, 1]), y)
            d2 = (m.cell_row[0, 0] - cells[:, :1]) ** 2 + (m.cell_col[0, 0] - cells[:, 1:]) ** 2
            soft = torch.softmax(-d2 / 2.0, dim=1)
            ce = -(soft * torch.log_softmax(m.peak_logits(f), 1)).sum(1).mean()
        return float(pose), float(ce)

    m.eval()
    p0, c0 = terms()
    for _ in range(25):
        m.train()
        loss = m.train_loss(imgs, y, loss_fn)
        opt.zero_grad()
        loss.backward()
        opt.step()
    m.eval()
    p1, c1 = terms()
    assert p1 < 0.6 * p0 and c1 < c0 - 0.5


@pytest.mark.parametrize("head, kw", [("softargmax", {"map_size": 32}), ("centre", {})])
def test_onnx_export_matches_torch(head, kw, tmp_path):
    pytest.importorskip("onnxruntime")
    from common import ort_outputs, ort_session
    from export_onnx import export
    torch.manual_seed(0)
    m = build_model(head, **kw).eval()
    export(m, tmp_path / "m.onnx")
    imgs = rand_images(6)
    t = predict_outputs(m, imgs)
    o = ort_outputs(ort_session(tmp_path / "m.onnx", 1), imgs)
    assert np.abs(t - o).max() < 1e-4


@pytest.mark.parametrize("head, kw", [("softargmax", {}), ("centre", {})])
def test_own_score_is_the_keypoint_maps_soft_peak(head, kw):
    """scored() returns forward's outputs bit for bit (the same ops), and a score equal to
    the logistic of the mean over the keypoint maps of log(mean of exp of the map's raw
    values) + log(its softmax's mass within 2 cells of the softmax's mean, the window's edge a
    one-cell ramp), computed here in
    NumPy float64 from the maps themselves (the softargmax head: its whole map is the
    softmax's; float32 against float64: 1e-5)."""
    torch.manual_seed(0)
    m = build_model(head, **kw).eval()
    x = to_input(rand_images(5))
    with torch.no_grad():
        out, score = m.scored(x)
        maps = m.to_maps(m._features(x)).numpy().astype(np.float64)
        assert torch.equal(out, m(x))
        t = float(m.softargmax.log_temp.exp())
    if head == "centre":
        return                    # its softmax is windowed: the bit-for-bit pose check only
    b, k, s, _ = maps.shape
    z = maps.reshape(b, k, -1)
    lme = np.log(np.exp(z).mean(-1))
    p = np.exp(z / t - (z / t).max(-1, keepdims=True))
    p /= p.sum(-1, keepdims=True)
    g = np.linspace(-1, 1, s)
    gv, gu = np.meshgrid(g, g, indexing="ij")
    u, v = (p * gu.ravel()).sum(-1), (p * gv.ravel()).sum(-1)
    d2 = ((gu.ravel() - u[..., None]) ** 2 + (gv.ravel() - v[..., None]) ** 2) / (2 / (s - 1)) ** 2
    # the window: weight 1 to 1.5 cells, a linear ramp to 0 at 2.5 (model.PEAK_RADIUS 2)
    mass = (p * np.clip(2.5 - np.sqrt(d2), 0, 1)).sum(-1)
    want = 1 / (1 + np.exp(-(lme + np.log(np.maximum(mass, 1e-6))).mean(1)))
    assert score.shape == (5,) and np.abs(score.numpy() - want).max() < 1e-5


@pytest.mark.parametrize("head", ["softargmax", "centre"])
def test_onnx_score_output_matches_torch(head, tmp_path):
    """The exported graph's second output is the torch score (the bound of the pose output's
    check, 1e-4), its first the pose as the one-output graph gave it."""
    pytest.importorskip("onnxruntime")
    from common import ONNX_SCORE, load_onnx, ort_outputs, ort_session
    from export_onnx import export
    from model import predict_scores
    torch.manual_seed(0)
    m = build_model(head).eval()
    export(m, tmp_path / "m.onnx")
    imgs = rand_images(6)
    sess = ort_session(tmp_path / "m.onnx", 1)
    assert np.abs(ort_outputs(sess, imgs, output=ONNX_SCORE) - predict_scores(m, imgs)).max() < 1e-4
    pose, score = load_onnx(tmp_path / "m.onnx", 1, scored=True)(imgs)
    assert np.array_equal(pose, load_onnx(tmp_path / "m.onnx", 1)(imgs))
    assert np.array_equal(score, ort_outputs(sess, imgs, output=ONNX_SCORE))


def test_graph_without_a_score_is_refused_for_the_own_score(tmp_path):
    """A flat head's export has the pose output alone: its own score is a one-line error
    naming --verify."""
    pytest.importorskip("onnxruntime")
    from common import UserError, load_onnx
    from export_onnx import export
    export(build_model("flat").eval(), tmp_path / "f.onnx")
    load_onnx(tmp_path / "f.onnx", 1)                       # the pose alone still loads
    with pytest.raises(UserError, match="--verify"):
        load_onnx(tmp_path / "f.onnx", 1, scored=True)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    d = tmp_path_factory.mktemp("data")
    run_script("gen_dataset.py", "--regime", "hard", "--n", 96, "--n-val", 32, "--data", d)
    return d


@pytest.mark.parametrize("extra", [["--map-size", "32", "--bf16"], ["--coordconv"],
                                   ["--head", "centre", "--bf16"], ["--no-channels-last"]])
def test_train_option_smoke(extra, tiny_data, tmp_path):
    """Every training option runs end to end at tiny size, records itself in metrics.json
    and the checkpoint, and rebuilds from the checkpoint to the recorded val predictions."""
    import json
    from model import load_checkpoint
    from common import labels_to_pose, load_split, outputs_to_pose, pose_metrics
    out = tmp_path / "run"
    r = run_script("train.py", "--regime", "hard", "--epochs", 2, "--batch", 16, "--data",
                   tiny_data, "--out", out, "--no-progress", *extra, check=False)
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    flags = {"--map-size": ("map_size", 32), "--bf16": ("bf16", True),
             "--coordconv": ("coordconv", True), "--no-channels-last": ("channels_last", False),
             "--head": ("head", "centre")}
    for f in extra:
        if f in flags:
            key, val = flags[f]
            assert m["config"][key] == val
    model, ck = load_checkpoint(out / "final.pt")
    assert ck["config"] == m["config"]
    imgs, labels, _ = load_split("hard", "val", tiny_data)
    fresh = pose_metrics(outputs_to_pose(predict_outputs(model, imgs)), labels_to_pose(labels))
    # train.py's final val pass runs outside autocast (fp32, channels_last where trained so):
    # only the memory layout's summation order separates it from this contiguous re-score
    for k in ("median_xy_mm", "p95_xy_mm", "median_yaw_deg"):
        assert abs(fresh[k] - m[k]) <= 1e-3
