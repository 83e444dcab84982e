"""Tier 1: the regime registry and the `field` regime.

What is checked, and against what:
  * registry: names, fixed ids, unknown names fail in one line, every robustness column loads;
  * easy/hard byte-identical to the pre-registry generator (hashes of its output, commit
    690f858, and the first val images of data/ when it is there);
  * determinism: field serial == 2 workers == the same run again; another seed differs;
  * the side file records the draws (each image re-rendered from its row alone is
    byte-identical), and a few hundred draws respect every range of the
    field regime's spec (HSV read back with colorsys, not with the sampler's own conversion);
  * distractor clearance worked out independently of the sampler (dense boundary samples
    and local-frame inside tests), and on renders: no distractor pixel inside the cube's
    projected silhouette (segmentation render vs the hull of the projected corners);
  * the table texture on a render: checker period, phase and orientation; a plain texture
    reproduces the untextured table; the camera model against hand-computed values;
  * a variant is hard val with exactly one effect: same labels, and the same pixels away
    from the effect.
Most of the cost is the 2-worker start-up and the shadowed renders.
"""
import colorsys
import hashlib
import math

import numpy as np
import pytest

import common as C
import regimes as R

# sha256 (first 16 hex) of images bytes + labels bytes per split, written by the generator
# as it was before the registry (git show 690f858:gen_dataset.py), seed 3, 12 train + 5 val
OLD_GENERATOR = {("easy", "train"): "2fd47bc26df37a09", ("easy", "val"): "674c9ca636160f87",
                 ("hard", "train"): "92838c6893842b85", ("hard", "val"): "380b24edb104f75b"}


def digest(d, split):
    h = hashlib.sha256()
    for k in ("images", "labels"):
        h.update(np.load(d / f"{split}_{k}.npy").tobytes())
    return h.hexdigest()[:16]


# --- the registry ---------------------------------------------------------------------------
def test_registry_names_ids_and_order():
    assert C.REGIMES == tuple(R.REGISTRY) and C.REGIMES[:2] == ("easy", "hard")
    assert [R.REGISTRY[n].id for n in ("easy", "hard", "field")] == [0, 1, 2]
    ids = [r.id for r in R.REGISTRY.values()]
    assert len(set(ids)) == len(ids)                       # a new regime takes a new id
    assert all(v.base in R.REGISTRY for v in R.VARIANTS.values())
    assert R.ROBUSTNESS_COLUMNS[0] == "hard" and R.ROBUSTNESS_COLUMNS[-1] == "field"
    assert not set(R.VARIANTS) & set(R.REGISTRY)           # one namespace for load_split


@pytest.mark.parametrize("call", [lambda: R.get("medium"), lambda: C.load_split("medium", "val"),
                                  lambda: C.load_split("blur1", "train")])
def test_unknown_names_are_one_line_errors(call):
    with pytest.raises(C.UserError) as e:
        call()
    assert "\n" not in str(e.value) and ("medium" in str(e.value) or "val split only" in str(e.value))


@pytest.mark.parametrize("args, msg", [(["--variant", "blur1", "--n", "5"], "val split only"),
                                       (["--regime", "field", "--workers", "0"], "--workers must be"),
                                       (["--variant", "jpeg75", "--n-val", "0"], "--n-val must be")])
def test_gen_dataset_bad_options_are_one_line(args, msg, tmp_path):
    from conftest import run_script
    r = run_script("gen_dataset.py", *args, "--data", tmp_path, check=False, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and msg in r.stderr, r.stderr
    assert not list(tmp_path.iterdir())


def test_sample_appearance_dispatches_on_the_record():
    from gen_dataset import sample_appearance
    with pytest.raises(C.UserError, match="unknown regime 'medium'"):
        sample_appearance(np.random.default_rng(0), "medium")       # was: silently hard
    a = sample_appearance(np.random.default_rng(7), "field")
    b = sample_appearance(np.random.default_rng(7), "hard")
    assert a == b                                                   # field = hard's draws + effects
    rng = np.random.default_rng(7)
    assert sample_appearance(rng, "easy")[0] == C.EASY_CUBE_RGBA
    assert rng.random() == np.random.default_rng(7).random()       # easy draws nothing


def test_variants_are_the_issue_columns_at_their_severities():
    assert list(R.VARIANTS) == ["shadows", "checker", "grain", "distract1", "distract4",
                                "blur0.5", "blur1", "blur1.5", "noise_mild", "noise_harsh",
                                "jpeg90", "jpeg75", "jpeg50", "exposure0.75", "exposure1.25"]
    V, F = R.VARIANTS, R.FIELD_CAMERA
    # mildest / harshest noise of the field ranges: most electrons per level, least read noise
    assert V["noise_mild"].camera.noise_gain == (F.noise_gain[1],) * 2
    assert V["noise_mild"].camera.read_noise == (F.read_noise[0],) * 2
    assert V["noise_harsh"].camera.noise_gain == (F.noise_gain[0],) * 2
    assert V["noise_harsh"].camera.read_noise == (F.read_noise[1],) * 2
    assert V["blur1.5"].camera.blur_px == (1.5, 1.5) and V["jpeg50"].camera.jpeg_quality == (50, 50)
    assert V["jpeg50"].camera.jpeg_prob == 1.0 and V["exposure0.75"].camera.exposure == (0.75, 0.75)
    assert V["distract4"].render.distractors == (4, 4) and V["shadows"].render.shadows
    # every other variant changes one thing: no render effects on camera variants and back
    for v in V.values():
        assert (v.render is None) != (v.camera is None), v.name


# --- byte identity and determinism ------------------------------------------------------------
def test_easy_hard_byte_identical_to_the_old_generator(tmp_path):
    from gen_dataset import generate
    for regime in ("easy", "hard"):
        d, _ = generate(regime, 12, 5, seed=3, data_dir=tmp_path, progress=False)
        for split in C.SPLITS:
            assert digest(d, split) == OLD_GENERATOR[regime, split], (regime, split)


@pytest.mark.parametrize("regime", ["easy", "hard"])
def test_val_prefix_equals_the_tracked_data(tmp_path, regime):
    # data/ was rendered by the pre-registry generator (seed 0); the val stream does not
    # depend on n, so the first images of a fresh val split must be its first images
    try:
        old, old_labels, _ = C.load_split(regime, "val")
    except C.UserError:
        pytest.skip(f"data/{regime} not generated")
    from gen_dataset import generate
    d, _ = generate(regime, 0, 6, seed=0, data_dir=tmp_path, progress=False)
    assert np.array_equal(np.load(d / "val_images.npy"), old[:6])
    assert np.array_equal(np.load(d / "val_labels.npy"), old_labels[:6])


@pytest.fixture(scope="module")
def field_runs(tmp_path_factory):
    from gen_dataset import generate
    t = tmp_path_factory.mktemp("field")
    runs = {"serial": generate("field", 10, 6, seed=0, data_dir=t / "a", progress=False)[0],
            "again": generate("field", 10, 6, seed=0, data_dir=t / "b", progress=False)[0],
            "workers2": generate("field", 10, 6, seed=0, data_dir=t / "c", progress=False,
                                 workers=2)[0],
            "seed1": generate("field", 10, 6, seed=1, data_dir=t / "d", progress=False)[0]}
    return runs


def test_field_is_deterministic_and_worker_count_free(field_runs):
    a = field_runs["serial"]
    for other in ("again", "workers2"):
        b = field_runs[other]
        for split in C.SPLITS:
            for k in ("images", "labels"):
                assert (a / f"{split}_{k}.npy").read_bytes() == (b / f"{split}_{k}.npy").read_bytes()
            pa, pb = np.load(a / f"{split}_params.npz"), np.load(b / f"{split}_params.npz")
            assert set(pa.files) == set(pb.files)
            for f in pa.files:
                np.testing.assert_array_equal(pa[f], pb[f])
    c = field_runs["seed1"]
    assert (a / "train_images.npy").read_bytes() != (c / "train_images.npy").read_bytes()
    assert not list(a.parent.glob(".field.*"))               # no temporary directory left


def draw_from_side_file(p, i, labels, key):
    """Image i's draw dict rebuilt from the side-file columns alone (the inverse of what
    the generator wrote, written here, not regimes.params_columns), its pose from the
    labels, its per-image key from the documented stream key [seed, id, split, i]."""
    kinds, types = [str(k) for k in p["texture_kinds"]], [str(t) for t in p["distractor_types"]]
    x, y, yaw = C.labels_to_pose(labels[i:i + 1])[0]
    tex = None if p["texture_kind"][i] < 0 else {
        "kind": kinds[p["texture_kind"][i]], "period_m": float(p["texture_period_m"][i]),
        "contrast": float(p["texture_contrast"][i]),
        "phase_m": tuple(float(v) for v in p["texture_phase_m"][i])}
    dis = [{"type": types[p["distractor_type"][i, k]], "x": float(p["distractor_pose"][i, k, 0]),
            "y": float(p["distractor_pose"][i, k, 1]), "yaw": float(p["distractor_pose"][i, k, 2]),
            "size": tuple(float(v) for v in p["distractor_size"][i, k]),
            "rgb": tuple(float(v) for v in p["distractor_rgb"][i, k])}
           for k in range(p["n_distractors"][i])]
    cam = {"gain": float(p["exposure_gain"][i]), "wb": tuple(float(v) for v in p["white_balance"][i]),
           "blur_px": float(p["blur_px"][i]), "noise_gain": float(p["noise_gain"][i]),
           "read_noise": float(p["read_noise"][i]), "jpeg_quality": int(p["jpeg_quality"][i])}
    return {"x": float(x), "y": float(y), "yaw": float(yaw),
            "cube_rgba": (*map(float, p["cube_rgb"][i]), 1.0),
            "table_rgba": (*map(float, p["table_rgb"][i]), 1.0),
            "light_pos": tuple(float(v) for v in p["light_pos"][i]),
            "light_diffuse": float(p["light_diffuse"][i]), "key": key, "texture": tex,
            "distractors": dis, "camera": cam}


def test_field_side_file_records_the_draws(field_runs):
    """The side file holds what each image was rendered with: image i re-rendered from its
    params.npz row (and its label) alone is byte-identical to the stored image. A column
    recorded wrong (another image's light, the table shade before the tint, a distractor's
    size in the wrong order) re-renders a different image."""
    from gen_dataset import Scene, render_draw
    reg = R.get("field")
    d = field_runs["serial"]
    scene = Scene(render_fx=reg.render)
    try:
        for s, (split, n) in enumerate((("train", 10), ("val", 6))):
            p = np.load(d / f"{split}_params.npz")
            labels, images = np.load(d / f"{split}_labels.npy"), np.load(d / f"{split}_images.npy")
            for i in range(n):
                again = render_draw(scene, draw_from_side_file(p, i, labels, [0, reg.id, s, i]))
                assert np.array_equal(again, images[i]), f"{split} image {i}"
    finally:
        scene.close()
    # per-image streams: image i drawn alone is image i of the split
    alone = R.params_columns([R.draw_image(reg, 0, "val", 5, geo=C.GEOMETRY)])
    for f, col in R.params_columns(draw_split_field(6)[-1:]).items():
        np.testing.assert_array_equal(alone[f], col, err_msg=f)


def draw_split_field(n):
    from gen_dataset import draw_split
    return draw_split(R.get("field"), 0, "val", n)


# --- ranges of the spec, read from the side-file columns of 400 draws ---------------------------
@pytest.fixture(scope="module")
def draws400():
    from gen_dataset import draw_split
    return R.params_columns(draw_split(R.get("field"), 0, "val", 400)), \
        draw_split(R.get("field"), 0, "val", 400)


def within(a, lo, hi):
    a = np.asarray(a)
    return bool(np.all((a >= lo) & (a <= hi)))


def test_field_ranges(draws400):
    p, draws = draws400
    n = 400
    four_sigma = lambda prob: 4 * math.sqrt(n * prob * (1 - prob))       # noqa: E731
    kinds = p["texture_kind"]
    for k in range(3):                                       # equal probability
        assert abs((kinds == k).sum() - n / 3) < four_sigma(1 / 3)
    chk = kinds == 1
    assert within(p["texture_period_m"][chk], 0.01, 0.05) and np.isnan(p["texture_period_m"][~chk]).all()
    assert within(p["texture_contrast"][kinds > 0], 0.0, 0.15) and (p["texture_contrast"][kinds == 0] == 0).all()
    assert p["texture_contrast"][kinds > 0].max() > 0.14     # the range is used, not a corner of it
    nd = p["n_distractors"]
    assert set(nd) == {0, 1, 2, 3, 4} and abs(nd.mean() - 2.0) < 4 * math.sqrt(2 / n)
    cam = {"exposure_gain": (0.75, 1.25), "white_balance": (0.92, 1.08), "blur_px": (0.0, 1.0),
           "noise_gain": (4.0, 40.0), "read_noise": (0.0, 4.0)}
    for f, (lo, hi) in cam.items():
        assert within(p[f], lo, hi), f
        assert np.ptp(p[f]) > 0.9 * (hi - lo), f
    q = p["jpeg_quality"]
    assert abs((q > 0).sum() - n / 2) < four_sigma(0.5)
    assert within(q[q > 0], 60, 95) and q[q > 0].min() <= 62 and q[q > 0].max() >= 93
    # hard's appearance draws, read back through colorsys
    hsv = np.array([colorsys.rgb_to_hsv(*c) for c in p["cube_rgb"]])
    assert within(hsv[:, 1], 0.6 - 1e-9, 1.0) and within(hsv[:, 2], 0.5 - 1e-9, 1.0)
    assert within(p["light_pos"][:, :2], -0.5, 0.5) and within(p["light_pos"][:, 2], 0.9, 1.4)
    assert within(p["light_diffuse"], 0.4, 1.0)
    grey = p["table_rgb"][:, 0]
    assert within(grey, 0.25, 0.85) and within(p["table_rgb"][:, 1:] / grey[:, None], 0.9, 1.1)
    assert within(np.array([[d["x"], d["y"]] for d in draws]), -C.XY_RANGE, C.XY_RANGE)


def test_distractor_shapes_sizes_colours(draws400):
    p, _ = draws400
    t, size, pose, rgb = p["distractor_type"], p["distractor_size"], p["distractor_pose"], p["distractor_rgb"]
    used = t >= 0
    assert (used.sum(axis=1) == p["n_distractors"]).all()
    assert set(t[used]) == {0, 1, 2, 3, 4}
    names = [str(s) for s in p["distractor_types"]]
    spec = {"sphere": [(0.01, 0.02)], "cylinder": [(0.01, 0.02), (0.005, 0.02)],
            "disc": [(0.015, 0.035), (0.001, 0.002)], "mat": [(0.015, 0.04), None, (0.001, 0.002)],
            "capsule": [(0.007, 0.012), (0.015, 0.03)]}
    for k, name in enumerate(names):
        s = size[t == k]
        for j, r in enumerate(spec[name]):
            if r:
                assert within(s[:, j], *r), (name, j)
    mats = size[t == names.index("mat")]
    assert within(mats[:, 1] / mats[:, 0], 0.3, 0.67)        # never square
    assert within(pose[used][:, :2], -0.14, 0.14)
    hsv = np.array([colorsys.rgb_to_hsv(*c) for c in rgb[used]])
    assert within(hsv[:, 1], 0.3 - 1e-9, 1.0) and within(hsv[:, 2], 0.3 - 1e-9, 1.0)
    assert hsv[:, 1].max() > 0.95 and hsv[:, 1].min() < 0.35


# --- distractor clearance, worked out without the sampler's geometry ---------------------------
def boundary_points(type_name, x, y, yaw, size, step=2e-4):
    """Dense points on the footprint's boundary (world m), from the shape's definition."""
    c, s = math.cos(yaw), math.sin(yaw)
    if type_name == "mat":
        a, b = size[0], size[1]
        ts = np.arange(-1, 1, step / max(a, b))
        local = np.concatenate([np.c_[a * ts, np.full_like(ts, b)], np.c_[a * ts, np.full_like(ts, -b)],
                                np.c_[np.full_like(ts, a), b * ts], np.c_[np.full_like(ts, -a), b * ts]])
    elif type_name == "capsule":
        r, hl = size[0], size[1]
        ang = np.linspace(0, 2 * np.pi, int(2 * np.pi * r / step) + 8)
        ts = np.arange(-hl, hl, step)
        local = np.concatenate([np.c_[hl + r * np.cos(ang), r * np.sin(ang)],
                                np.c_[-hl + r * np.cos(ang), r * np.sin(ang)],
                                np.c_[ts, np.full_like(ts, r)], np.c_[ts, np.full_like(ts, -r)]])
        # only the outer half of each end circle is boundary; the inner halves lie inside,
        # which makes them harmless extra samples for a minimum-distance check
    else:
        r = size[0]
        ang = np.linspace(0, 2 * np.pi, int(2 * np.pi * r / step) + 8)
        local = np.c_[r * np.cos(ang), r * np.sin(ang)]
    return local @ np.array([[c, s], [-s, c]]) + [x, y]


def inside(type_name, x, y, yaw, size, pts):
    """Points inside the footprint, tested in the shape's own frame."""
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(pts) - [x, y]
    u, v = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
    if type_name == "mat":
        return (np.abs(u) <= size[0]) & (np.abs(v) <= size[1])
    if type_name == "capsule":
        return np.hypot(u - np.clip(u, -size[1], size[1]), v) <= size[0]
    return np.hypot(u, v) <= size[0]


def test_distractor_clearance_and_no_overlap(draws400):
    p, draws = draws400
    need = C.CUBE_HALF * math.sqrt(2) + 0.005
    names = [str(s) for s in p["distractor_types"]]
    closest, checked = np.inf, 0
    for i, d in enumerate(draws):
        objs = [(names[p["distractor_type"][i, k]], *p["distractor_pose"][i, k], p["distractor_size"][i, k])
                for k in range(p["n_distractors"][i])]
        for o in objs:
            bp = boundary_points(*o)
            assert not inside(*o, [[d["x"], d["y"]]])[0]
            gap = np.hypot(bp[:, 0] - d["x"], bp[:, 1] - d["y"]).min() - need
            assert gap >= -1e-6, (i, o, gap)
            closest = min(closest, gap)
            checked += 1
        for a in range(len(objs)):
            for b in range(a + 1, len(objs)):
                assert not inside(*objs[b], boundary_points(*objs[a])).any(), (i, a, b)
                assert not inside(*objs[a], boundary_points(*objs[b])).any(), (i, a, b)
    assert checked > 600 and closest < 0.002      # the bound is reached, so it is the binding one


def test_no_distractor_pixel_on_the_cube_silhouette():
    # segmentation renders of 4-distractor scenes: the pixels whose centres lie inside the
    # hull of the cube's 8 projected corners must all belong to the cube
    import cv2
    import mujoco
    from gen_dataset import Scene, draw_split
    reg = R.get("distract4")
    scene = Scene(C.IMG, reg.render)
    scene.renderer.enable_segmentation_rendering()
    slots = {g for g, _ in scene.slots.values()}
    jj, ii = np.meshgrid(np.arange(C.IMG), np.arange(C.IMG))
    near = 0
    try:
        for d in draw_split(reg, 11, "val", 60):
            scene.set_appearance(d["cube_rgba"], d["table_rgba"], d["light_pos"], d["light_diffuse"])
            scene.set_effects(d)
            seg = scene.render(d["x"], d["y"], d["yaw"])
            hull = cv2.convexHull(C.project_points(C.cube_corners(d["x"], d["y"], d["yaw"])).astype(np.float32))
            mask = np.zeros((C.IMG, C.IMG), np.uint8)
            cv2.fillConvexPoly(mask, np.rint(hull[:, 0] * 16).astype(np.int32), 1, cv2.LINE_8, 4)
            mask = cv2.erode(mask, np.ones((3, 3), np.uint8)).astype(bool)   # 1 px in from the edge
            geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
            on_cube = geom & (seg[..., 0] == scene.cube)
            on_distractor = geom & np.isin(seg[..., 0], list(slots))
            assert on_distractor.any()
            assert not (on_distractor & mask).any(), d["key"]
            assert on_cube[mask].mean() == 1.0                 # the hull is the cube's
            near += bool((on_distractor & cv2.dilate(mask.astype(np.uint8), np.ones((9, 9))).astype(bool)).any())
    finally:
        scene.close()
    assert near >= 1          # some distractors come within a few pixels: the check can bite


# --- the table texture and the camera model on renders -----------------------------------------
def render_one(fx, d, seg=False):
    from gen_dataset import Scene, render_draw
    scene = Scene(C.IMG, fx)
    try:
        return render_draw(scene, d)
    finally:
        scene.close()


def base_draw(**kw):
    d = {"x": 0.07, "y": 0.07, "yaw": 0.3, "cube_rgba": (0.2, 0.3, 0.9, 1.0),
         "table_rgba": (0.5, 0.5, 0.5, 1.0), "light_pos": (0.0, 0.0, 1.2), "light_diffuse": 0.7,
         "key": [0, 99, 1, 0], "texture": None, "distractors": [], "camera": None}
    d.update(kw)
    return d


def test_checker_period_phase_and_orientation_on_a_render():
    # phase_y = 3P/8: read with the rows the other way up it becomes -3P/8 - P/2 = P/8 (mod
    # P), a quarter period off, which decorrelates the pattern completely
    P, phase = 0.04, (0.013, 0.015)
    tex = {"kind": "checker", "period_m": P, "contrast": 0.15, "phase_m": phase}
    img = render_one(R.RenderEffects(textures=("checker",)), base_draw(texture=tex)).astype(float)
    # every pixel centre seen on the table plane (depth CAM_HEIGHT), away from the cube
    j, i = np.meshgrid(np.arange(C.IMG), np.arange(C.IMG))
    f = C.focal_px()
    x = (j - C.principal_point()) * C.CAM_HEIGHT / f
    y = (C.principal_point() - i) * C.CAM_HEIGHT / f
    sq = lambda t, ph, per: np.where(np.mod(t - ph, per) < per / 2, 1.0, -1.0)   # noqa: E731
    cu, cv = C.world_to_pixel(0.07, 0.07)
    keep = np.hypot(j - cu, i - cv) > 25                        # away from the cube
    g = img[..., 1]
    import cv2
    hp = (g - cv2.GaussianBlur(g, (0, 0), 6))[keep]             # the pattern without the light falloff

    def corr(per, ph, ysign=1):
        pred = (sq(x, ph[0], per) * sq(ysign * y, ph[1], per))[keep]
        return np.corrcoef(pred, hp)[0, 1]
    assert corr(P, phase) > 0.85
    assert corr(P, (phase[0] + P / 2, phase[1])) < -0.85       # half a period off: inverted
    assert abs(corr(P, phase, ysign=-1)) < 0.5                  # texture rows the other way up
    assert abs(corr(1.1 * P, phase)) < 0.5                      # the period is the one recorded


def test_plain_texture_reproduces_the_untextured_table():
    # the texture is a pattern multiplying the table colour, so "plain" is all 255: the same
    # bytes as no texture, light fall-off included (a texture carrying the colour would lose
    # the fall-off: OpenGL clamps the lit colour to 1 before modulating the texture)
    tex = {"kind": "plain", "period_m": float("nan"), "contrast": 0.0, "phase_m": (np.nan, np.nan)}
    for table in [(0.3, 0.28, 0.33, 1.0), (0.8, 0.85, 0.75, 1.0), (0.5, 0.5, 0.5, 1.0)]:
        d = base_draw(table_rgba=table)
        a = render_one(None, d)
        assert np.array_equal(render_one(R.RenderEffects(textures=("plain",)), dict(d, texture=tex)), a)


def test_texture_contrast_is_michelson_on_the_table():
    # a 5 cm checker at contrast 0.15: bright tiles at the untextured shade, dark tiles at
    # (1 - c) / (1 + c) of it, read where the light is dim enough not to saturate
    tex = {"kind": "checker", "period_m": 0.05, "contrast": 0.15, "phase_m": (0.0, 0.0)}
    d = base_draw(table_rgba=(0.3, 0.3, 0.3, 1.0), light_diffuse=0.4)
    plain = render_one(None, d).astype(float)[..., 1]
    chk = render_one(R.RenderEffects(textures=("checker",)), dict(d, texture=tex)).astype(float)[..., 1]
    j, i = np.meshgrid(np.arange(C.IMG), np.arange(C.IMG))
    x = (j - C.principal_point()) * C.CAM_HEIGHT / C.focal_px()
    y = (C.principal_point() - i) * C.CAM_HEIGHT / C.focal_px()
    mx, my = np.mod(x, 0.05), np.mod(y, 0.05)
    interior = (np.abs(mx - 0.0125) < 0.008) | (np.abs(mx - 0.0375) < 0.008)   # 2 px from edges
    interior &= (np.abs(my - 0.0125) < 0.008) | (np.abs(my - 0.0375) < 0.008)
    cu, cv = C.world_to_pixel(0.07, 0.07)
    interior &= np.hypot(j - cu, i - cv) > 25                                  # off the cube
    bright = interior & ((mx < 0.025) == (my < 0.025))
    ratio_b = (chk[bright] / plain[bright]).mean()
    ratio_d = (chk[interior & ~bright] / plain[interior & ~bright]).mean()
    assert abs(ratio_b - 1.0) < 0.01
    assert abs(ratio_d - 0.85 / 1.15) < 0.01


def test_effect_free_scene_renders_byte_identical():
    d = base_draw(x=0.01, y=-0.03)
    a = render_one(None, d)
    for fx in (R.RenderEffects(), R.RenderEffects(distractors=(0, 4)),
               R.RenderEffects(shadows=False, shadow_map=2048, distractors=(0, 2))):
        assert np.array_equal(render_one(fx, d), a), fx


def camera(**kw):
    c = {"gain": 1.0, "wb": (1.0, 1.0, 1.0), "blur_px": 0.0, "noise_gain": 0.0, "read_noise": 0.0,
         "jpeg_quality": 0}
    c.update(kw)
    return c


def test_camera_model_against_hand_computed_values():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (C.IMG, C.IMG, 3), dtype=np.uint8)
    assert np.array_equal(R.apply_camera(img, camera(), [1]), img)            # neutral = identity
    out = R.apply_camera(img, camera(gain=1.2, wb=(0.95, 1.0, 1.05)), [1]).astype(int)
    exact = img * np.array([114, 120, 126]) / 100                             # gain x wb
    tie = np.abs(np.mod(exact, 1) - 0.5) < 1e-9                               # x.5: either way
    ref = np.clip(np.floor(exact + 0.5), 0, 255)                              # saturates at 255
    assert (out == ref)[~tie].all() and (np.abs(out - ref)[tie] <= 1).all() and tie.any()
    # blur: the impulse response is the sampled, normalised Gaussian
    imp = np.zeros((C.IMG, C.IMG, 3), np.uint8)
    imp[64, 64] = 255
    k = np.exp(-np.arange(-4, 5) ** 2 / 2.0)
    k /= k.sum()
    out = R.apply_camera(imp, camera(blur_px=1.0), [1])[60:69, 60:69, 0]
    assert np.abs(out - 255 * np.outer(k, k)).max() <= 0.5
    # noise: variance I/g + sigma_r^2 (+ 1/12 from rounding to integers)
    flat = np.full((C.IMG, C.IMG, 3), 100, np.uint8)
    out = R.apply_camera(flat, camera(noise_gain=10.0, read_noise=3.0), [1]).astype(float)
    assert abs(out.var() - (100 / 10 + 9 + 1 / 12)) < 0.03 * 19.1
    assert abs(out.mean() - 100) < 0.05
    assert np.array_equal(out, R.apply_camera(flat, camera(noise_gain=10.0, read_noise=3.0), [1]))
    # JPEG: lower quality, larger error; colour order survives (a red patch stays red)
    smooth = np.clip(np.add.outer(np.arange(128), np.arange(128))[..., None] * [1, 0.5, 0.2], 0, 255)
    smooth = smooth.astype(np.uint8)
    err = {q: np.abs(R.apply_camera(smooth, camera(jpeg_quality=q), [1]).astype(int) - smooth).mean()
           for q in (95, 50)}
    assert 0 < err[95] < err[50]
    red = np.zeros((C.IMG, C.IMG, 3), np.uint8)
    red[32:96, 32:96] = (220, 20, 20)
    px = R.apply_camera(red, camera(jpeg_quality=75), [1])[64, 64].astype(int)
    assert px[0] > 190 and px[1] < 50 and px[2] < 50


# --- variants: hard val with exactly one effect ---------------------------------------------------
@pytest.fixture(scope="module")
def variant_runs(tmp_path_factory):
    from gen_dataset import generate
    t = tmp_path_factory.mktemp("robust")
    hard = generate("hard", 0, 6, seed=0, data_dir=t, progress=False)[0]
    return t, hard, {v: generate(v, None, 6, seed=0, data_dir=t, progress=False)[0]
                     for v in ("distract1", "blur1", "noise_harsh", "jpeg75", "shadows")}


def test_variants_share_hard_val_poses_and_appearance(variant_runs):
    t, hard, runs = variant_runs
    lab = np.load(hard / "val_labels.npy")
    hp = np.load(hard / "val_params.npz")
    for name, d in runs.items():
        images, labels, meta = C.load_split(name, "val", t)
        assert d == t / "robust" / name and meta["variant_of"] == "hard" and meta["n_train"] == 0
        np.testing.assert_array_equal(labels, lab)
        vp = np.load(d / "val_params.npz")
        for f in ("cube_rgb", "table_rgb", "light_pos", "light_diffuse"):
            np.testing.assert_array_equal(vp[f], hp[f])


def test_image_side_variant_is_the_camera_step_on_hard_val(variant_runs):
    t, hard, runs = variant_runs
    base = np.load(hard / "val_images.npy")
    for name in ("blur1", "noise_harsh", "jpeg75"):
        vp = np.load(runs[name] / "val_params.npz")
        got = np.load(runs[name] / "val_images.npy")
        for i in range(len(base)):
            cam = camera(gain=float(vp["exposure_gain"][i]), wb=tuple(vp["white_balance"][i]),
                         blur_px=float(vp["blur_px"][i]), noise_gain=float(vp["noise_gain"][i]),
                         read_noise=float(vp["read_noise"][i]), jpeg_quality=int(vp["jpeg_quality"][i]))
            assert np.array_equal(got[i], R.apply_camera(base[i], cam, [0, 1, 1, i])), (name, i)
        assert not np.array_equal(got, base)


def test_render_side_variant_changes_only_its_effect(variant_runs):
    import cv2
    t, hard, runs = variant_runs
    base = np.load(hard / "val_images.npy").astype(int)
    dis = np.load(runs["distract1"] / "val_images.npy").astype(int)
    vp = np.load(runs["distract1"] / "val_params.npz")
    assert (vp["n_distractors"] == 1).all()
    for i in range(len(base)):
        changed = np.abs(dis[i] - base[i]).max(axis=2) > 0
        x, y = vp["distractor_pose"][i, 0, :2]
        # everything that changed lies within the distractor's reach in the image: its
        # footprint radius (<= 4.5 cm) plus its height's outward spread, a generous 20 px
        u, v = C.world_to_pixel(x, y)
        far = np.hypot(*np.meshgrid(np.arange(128) - u, np.arange(128) - v)) > 20
        assert changed.any() and not (changed & far).any(), i
    sh = np.load(runs["shadows"] / "val_images.npy").astype(int)
    darker = (base - sh).max(axis=2)
    assert (sh <= base + 1).all()                 # shadows only remove light
    assert ((darker > 10).sum(axis=(1, 2)) > 30).all()   # and every image has a cast shadow
    del cv2
