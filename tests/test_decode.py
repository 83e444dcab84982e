"""The networks decode the camera's response (the tone curve in the model):
common.response_lut / to_nchw, model.to_input, the predictors' loader keywords and the two
engines agreeing on a decoded pbr image."""
import math

import numpy as np
import pytest

import common as C
import methods
import responses


def _srgb_decode_on_paper(v):
    """IEC 61966-2-1's decoding of one 8-bit value, written out: linear below 0.04045,
    ((e + 0.055) / 1.055) ** 2.4 above, times 255."""
    e = v / 255
    return 255 * (e / 12.92 if e <= 0.04045 else ((e + 0.055) / 1.055) ** 2.4)


def test_srgb_table_is_the_iec_curve():
    lut = C.response_lut("srgb")
    assert lut.shape == (256,) and lut.dtype == np.float32
    for v in (0, 1, 10, 11, 64, 128, 200, 255):
        assert math.isclose(lut[v], _srgb_decode_on_paper(v), rel_tol=1e-6, abs_tol=1e-5), v
    # mid-grey 128 is about a fifth of full scale in linear light, not a half
    assert 54.5 < lut[128] < 55.5


def test_linear_input_is_bit_for_bit_the_raw_pixels():
    img = np.random.default_rng(0).integers(0, 256, (3, 8, 8, 3), dtype=np.uint8)
    x = C.to_nchw(img)
    assert x.dtype == np.float32 and x.shape == (3, 3, 8, 8)
    assert np.array_equal(x, img.transpose(0, 3, 1, 2).astype(np.float32))
    dec = C.to_nchw(img, "srgb")
    assert np.array_equal(dec, C.response_lut("srgb")[img.transpose(0, 3, 1, 2)])
    assert (dec <= x + 1e-4).all() and (dec < x).any()     # decoding darkens the mid-tones


def test_torch_input_decodes_alike_in_both_layouts():
    torch = pytest.importorskip("torch")
    from model import to_input
    img = np.random.default_rng(1).integers(0, 256, (2, 16, 16, 3), dtype=np.uint8)
    a, b = to_input(img, response="srgb"), to_input(img, channels_last=True, response="srgb")
    assert torch.equal(a, b) and torch.equal(a, torch.from_numpy(C.to_nchw(img, "srgb")))


def test_unknown_response_is_one_line():
    with pytest.raises(C.UserError, match="unknown camera response 'log'"):
        C.response_lut("log")


def test_networks_take_the_regime_response_and_a_camera_file_replaces_it():
    onnx = methods.predictor("onnx")
    assert onnx._loader_kw("pbr", None)["response"] == "srgb"
    assert onnx._loader_kw("hard", None)["response"] == "linear"
    assert onnx._loader_kw("hard", C.CameraSpec(response="srgb"))["response"] == "srgb"
    # v2 knows masks, not intensities: it is given no response
    assert "response" not in methods.predictor("cv-v2")._loader_kw("pbr", None)


def test_onnx_and_torch_agree_on_decoded_pbr_images():
    """pbr's default network (hard's deployed net) through both engines on the quick
    start's pbr images: the same decoded input, the same answers (measured 2.7e-8 m)."""
    pytest.importorskip("torch")
    try:
        images = np.asarray(C.load_split("pbr", "val")[0][:16])
    except C.UserError:
        pytest.skip("data/pbr not rendered")
    a = methods.predictor("onnx").load(methods.model_path("onnx", "pbr"), 1, "pbr")
    b = methods.predictor("torch").load(methods.model_path("torch", "pbr"), 1, "pbr")
    assert "srgb decoded" in a.description and "srgb decoded" in b.description
    pa, pb = a(images), b(images)
    assert np.abs(pa[:, :2] - pb[:, :2]).max() < 1e-6
    # and decoding is not a no-op: the undecoded answers differ
    raw = methods.predictor("onnx").load(methods.model_path("onnx", "hard"), 1, "hard")(images)
    assert np.abs(raw[:, :2] - pa[:, :2]).max() > 1e-5


def test_networks_refuse_an_estimated_response_and_v3_takes_it():
    """A network decodes a known curve only: an `estimate` camera is one line naming the
    methods that can take it; v3 and the hybrid are passed it on."""
    cam = C.CameraSpec(response=responses.ESTIMATED_RESPONSE)
    for name in ("onnx", "torch"):
        # the deployed nets decode: refused when loaded (a raw-input one takes it:
        # tests/test_many_looks.py)
        with pytest.raises(C.UserError, match="decodes a known camera response only"):
            p = methods.predictor(name)
            p.load(methods.model_path(name, "hard"), 1, "hard", cam)
    for name in ("cv-v3", "hybrid"):
        assert methods.predictor(name)._loader_kw("hard", cam)["settings"].response == "estimate"
