"""Step 1: render labelled overhead images of the cube with MuJoCo (pbr: with Mitsuba 3).

The label is the input: each pose is written into qpos, mj_forward recomputes the scene
(no physics is stepped), and camera `top` renders it. What else is drawn per image -- cube
colour, table shade, light, and for `field` shadows, table texture, distractors and a
camera model -- is whatever the regime's record in regimes.py says; this script only turns
those draws into pixels. The draws are made in the main process (in image order, so the
sequential easy/hard streams stay byte-identical to the pre-registry generator); rendering
runs in `--workers` processes, one MuJoCo renderer each, and a parallel run writes exactly
the bytes a serial run does (test_regimes checks it).

Reads  scene.xml, regimes.py
Writes data/<regime>/{train,val}_images.npy  (N, 128, 128, 3) uint8, memory-mapped
       data/<regime>/{train,val}_labels.npy  (N, 5) float64: x, y, sin4yaw, cos4yaw, yaw
       data/<regime>/{train,val}_params.npz  every draw per image, one column per quantity
                                            (regimes.params_columns), to trace any failure
       data/<regime>/meta.json               sizes, seeds and streams, the regime record,
                                            render rates, versions, GL backend
       data/robust/<variant>/val_*, meta.json  with --variant (val split only)
       data/nocube/*                         with --variant nocube (no cube): field's draws,
                                            the cube not rendered; train and val
Each dataset directory is built under a temporary name and renamed when complete, and the
temporary one is removed on any failure, so an interrupted run never leaves a dataset that
looks finished.

    python gen_dataset.py --regime hard                 # 12 000 + 2 000 images
    python gen_dataset.py --regime field --workers 2    # (times: out/step_times.json)
    python gen_dataset.py --variant all                 # every robustness column, val only
    python gen_dataset.py --regime pbr --workers 2      # path-traced (render_pbr.py)
    python gen_dataset.py --regime pbr --quick          # the quick start's per-commit sample of 100
    python gen_dataset.py --regime pbr --ray HEAD:6379  # sharded over a Ray cluster (docs/cluster.md)
    python gen_dataset.py --variant nocube --workers 2  # 2 000 + 2 000 field scenes, no cube

--ray [ADDRESS] renders on Ray instead of local processes (the optional extra,
requirements-ray.txt): no address starts a local Ray, an address joins that cluster
(ray.init(address=...), the repo's code shipped as the job's working_dir). The draws are made
here, in image order, exactly as for local workers; the split is cut into chunks of draws,
each rendered by one Ray actor holding one renderer (one CPU each; a pbr renderer asks for
its PbrEffects.threads), and the pixels come back to this process, which writes them in
place. So the output is byte-for-byte the local run's whatever the cluster's size or order
of completion (tests/test_ray.py checks it); meta.json adds what ran it ("ray").

The pbr regime's record holds a regimes.PbrEffects instead of render effects: make_scene
builds render_pbr.PbrScene for it, whose render also returns the automatic exposure gain it
measured (recorded as pbr_auto_gain in the side file), and meta.json adds the Mitsuba and
Dr.Jit versions, the variant and the threads per worker.
"""
import argparse
import json
import math
import os
import shutil
import time
from pathlib import Path

import numpy as np

import regimes
from common import (CUBE_HALF, DEFAULT_CAMERA, GEOMETRY, IMG, LABEL_COLUMNS, REGIMES,  # noqa: F401
                    SCENE_XML, SPLITS, UserError, draw_split, labels_of, load_camera, load_split,
                    px_per_m, regime_dir, setup_gl)
from infra.machine import environment_info
from infra.processes import run_main
from infra.quick_sample import (QUICK_SEED_ENV, quick_salt, quick_sample, quick_sample_seed,
                                write_val_hashes)
from infra.shards import fill_rows, ray_session
from infra.stamps import data_content_sha256
from regimes import DETECTION_SETS, DISTRACTOR_TYPES, VARIANTS, hsv_to_rgb  # noqa: F401  (hsv_to_rgb: old import path)

setup_gl()
import mujoco  # noqa: E402  (MUJOCO_GL must be set before the import)

CHUNK = 100             # images per worker task at most: enough to amortise the pickling
HIDDEN_GROUP = 3        # geom group of unused distractor slots, switched off in the scene option
_GEOM_TYPE = {"sphere": mujoco.mjtGeom.mjGEOM_SPHERE, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
              "disc": mujoco.mjtGeom.mjGEOM_CYLINDER, "mat": mujoco.mjtGeom.mjGEOM_BOX,
              "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE}


def sample_appearance(rng, regime):
    """(cube_rgba, table_rgba, light_pos, light_diffuse) drawn by the regime's own sampler."""
    return regimes.get(regime).appearance(rng)


def _effects_model(fx):
    """scene.xml plus what the render effects need: a shadow map, a table texture, hidden
    distractor slots (one mocap body per type per slot, so no geom ever changes type)."""
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    base = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    # the slots parked below the table would grow the scene's extent, and with it the clip
    # planes and the shadow frustum; pinned, an effect-free render is byte-identical to hard
    spec.stat.extent, spec.stat.center = base.stat.extent, base.stat.center
    if fx.shadows:
        spec.visual.quality.shadowsize = fx.shadow_map
    if fx.textures:
        spec.add_texture(name="table_tex", type=mujoco.mjtTexture.mjTEXTURE_2D,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT, width=regimes.TEX_SIZE,
                         height=regimes.TEX_SIZE, rgb1=[1, 1, 1], rgb2=[1, 1, 1], nchannel=3)
        # texuniform off, texrepeat 1: one copy of the texture spans the whole table plane
        mat = spec.add_material(name="table_mat", texuniform=False, texrepeat=[1, 1],
                                rgba=[1, 1, 1, 1])
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "table_tex"
        next(g for g in spec.geoms if g.name == "table").material = "table_mat"
    for k in range(fx.distractors[1]):
        for t in DISTRACTOR_TYPES:
            body = spec.worldbody.add_body(name=f"d{k}_{t}", mocap=True, pos=[0, 0, -1])
            body.add_geom(name=f"d{k}_{t}", type=_GEOM_TYPE[t], size=[0.01, 0.01, 0.01],
                          contype=0, conaffinity=0, group=HIDDEN_GROUP)
    return spec.compile()


def render_camera(camera):
    """(height m, vertical FOV deg) MuJoCo's camera `top` is given for a common.CameraSpec,
    or a UserError naming what MuJoCo's pinhole (square pixels, centred axis) or this scene
    (its cube, its linear pixels, IMG x IMG) cannot draw."""
    problems = []
    if camera.cube_half_m != CUBE_HALF:
        problems.append(f"cube_half_m {camera.cube_half_m:g} (the scene's cube is {CUBE_HALF:g})")
    if camera.response not in (None, "linear"):
        problems.append(f"response {camera.response} (MuJoCo's pixels are linear)")
    if (camera.width, camera.height) != (IMG, IMG):
        problems.append(f"{camera.width} x {camera.height} px (renders are {IMG} x {IMG})")
    if not (math.isclose(camera.fx, camera.fy, rel_tol=1e-9)
            and math.isclose(camera.cx, (camera.width - 1) / 2) and math.isclose(camera.cy, (camera.height - 1) / 2)):
        problems.append("fx != fy or an off-centre cx, cy (MuJoCo's camera has neither)")
    if problems:
        raise UserError("cannot render camera: " + "; ".join(problems))
    fovy = camera.fovy_deg
    if fovy is None:
        fovy = math.degrees(2 * math.atan((camera.height / 2.0) / camera.fy))
    return camera.camera_height_m, fovy


class Scene:
    """scene.xml compiled once, with one offscreen renderer at size x size. With render
    effects (a regimes.RenderEffects) the model gains what they need; without, it is
    scene.xml exactly as before the registry. camera: a common.CameraSpec, set on `top`
    (its height and vertical FOV) at load; None = scene.xml's."""

    def __init__(self, size=IMG, render_fx=None, camera=None, cube=True):
        self.fx = render_fx
        self.model = (mujoco.MjModel.from_xml_path(str(SCENE_XML)) if render_fx is None
                      else _effects_model(render_fx))
        if camera is not None:
            top = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "top")
            self.model.cam_pos[top][2], self.model.cam_fovy[top] = render_camera(camera)
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, size, size)
        self.cube = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "cube")
        self.table = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "table")
        self.light = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_LIGHT, "l0")
        self.option, self.slots, self.textured = None, {}, False
        if render_fx is not None:
            self.model.light_castshadow[self.light] = bool(render_fx.shadows)
            self.textured = bool(render_fx.textures)
            self.table_mat = self.model.geom_matid[self.table]
            self.option = mujoco.MjvOption()
            self.option.geomgroup[HIDDEN_GROUP] = 0
            for k in range(render_fx.distractors[1]):
                for t in DISTRACTOR_TYPES:
                    g = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"d{k}_{t}")
                    self.slots[k, t] = g, self.model.body_mocapid[self.model.geom_bodyid[g]]
        if not cube:
            # a detection set (regimes.DETECTION_SETS): the cube is posed as drawn but left out
            # of the rendered scene, with its shadow; every other pixel is the regime's
            if self.option is None:
                raise ValueError("a hidden cube needs render effects (the scene option)")
            self.model.geom_group[self.cube] = HIDDEN_GROUP

    def set_appearance(self, cube_rgba, table_rgba, light_pos, light_diffuse):
        self.model.geom_rgba[self.cube] = cube_rgba
        self.model.geom_rgba[self.table] = table_rgba
        if self.textured:                # the renderer may take a material's rgba instead of
            self.model.mat_rgba[self.table_mat] = table_rgba     # the geom's: both carry it
        self.model.light_pos[self.light] = light_pos
        self.model.light_diffuse[self.light] = (light_diffuse,) * 3

    def set_effects(self, draw):
        """Apply one image's render-side draws (texture, distractors) from regimes.draw_image."""
        m = self.model
        if self.textured:
            tex = regimes.texture_image(draw["texture"], draw["key"], GEOMETRY.table_half)
            a = m.tex_adr[0]
            m.tex_data[a:a + tex.size] = tex.ravel()
            mujoco.mjr_uploadTexture(m, self.renderer._mjr_context, 0)
        for g, mocap in self.slots.values():
            m.geom_group[g] = HIDDEN_GROUP
            self.data.mocap_pos[mocap] = (0.0, 0.0, -1.0)
        for k, o in enumerate(draw["distractors"]):
            g, mocap = self.slots[k, o["type"]]
            m.geom_group[g] = 0
            m.geom_size[g] = o["size"]
            m.geom_rgba[g] = (*o["rgb"], 1.0)
            self.data.mocap_pos[mocap] = (o["x"], o["y"], regimes.distractor_height(o["type"], o["size"]))
            q = np.array([math.cos(o["yaw"] / 2), 0.0, 0.0, math.sin(o["yaw"] / 2)])
            if o["type"] == "capsule":   # MuJoCo's capsule axis is local z: lay it along x first
                mujoco.mju_mulQuat(q, q.copy(), np.array([math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0]))
            self.data.mocap_quat[mocap] = q

    def render(self, x, y, yaw, out=None):
        # quaternion about +z by yaw: (cos yaw/2, 0, 0, sin yaw/2) -- the half angle is the
        # quaternion convention, and forgetting it doubles every rotation silently
        self.data.qpos[:7] = [x, y, CUBE_HALF, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera="top", scene_option=self.option)
        return self.renderer.render(out=out)

    def close(self):
        self.renderer.close()     # explicit: a renderer freed at interpreter exit warns under EGL


def make_scene(fx, camera=None, cube=True):
    """The renderer a regime's record asks for: Mitsuba for a regimes.PbrEffects (the pbr
    regime, render_pbr.py), else MuJoCo's Scene with these render effects (None = scene.xml),
    camera (a common.CameraSpec; None = scene.xml's); cube False: the cube left out of the
    render (a detection set)."""
    if isinstance(fx, regimes.MITSUBA_EFFECTS):
        if camera is not None:
            raise UserError("--camera renders MuJoCo regimes only (pbr's camera is render_pbr's)")
        import render_pbr
        return (render_pbr.WildScene if isinstance(fx, regimes.WildEffects) else render_pbr.PbrScene)(fx)
    return Scene(IMG, fx, camera, cube)


def scene_effects(reg):
    """What make_scene needs from a regime record."""
    return reg.pbr if reg.pbr is not None else reg.render


def render_one(scene, d):
    """(image, per-image render record or None): the pbr renderer also reports what it
    measured (its automatic exposure gain), which goes into the side file."""
    if hasattr(scene, "render_draw"):
        return scene.render_draw(d)
    return render_draw(scene, d), None


def render_draw(scene, d):
    """One image from its draws: appearance, render effects, render, camera step."""
    scene.set_appearance(d["cube_rgba"], d["table_rgba"], d["light_pos"], d["light_diffuse"])
    if scene.fx is not None:
        scene.set_effects(d)
    img = scene.render(d["x"], d["y"], d["yaw"])
    return regimes.apply_camera(img, d["camera"], d["key"]) if d["camera"] else img


# --- rendering a split: one renderer per worker (infra/shards.py runs the workers) ---------
class ChunkRenderer:
    """One renderer, built once per worker (this process, a spawned process or a Ray actor:
    infra.shards.fill_rows): a chunk of draws in, its pixels and render records out."""

    def __init__(self, render_fx, camera=None, cube=True):
        self.scene = make_scene(render_fx, camera, cube)

    def render(self, start, draws):
        out = np.empty((len(draws), IMG, IMG, 3), np.uint8)
        infos = []
        for j, d in enumerate(draws):
            out[j], info = render_one(self.scene, d)
            infos.append(info)
        return start, out, infos

    def close(self):
        self.scene.close()


def render_images(render_fx, draws, path, workers=1, progress=True, desc="", infos=None,
                  ray=None, camera=None, cube=True):
    """Render every draw into a new (N, IMG, IMG, 3) uint8 .npy at path; returns img/s of the
    rendering itself (worker start-up excluded). render_fx: a RenderEffects, a PbrEffects or
    None (scene_effects(reg)). A list passed as `infos` receives each image's render record
    (None for MuJoCo), in image order. ray: a RaySession (ray_connect) to render on its
    actors instead of `workers` local processes. camera: a common.CameraSpec for `top`
    (None = scene.xml's). cube False: the cube left out (Regime.cube)."""
    from tqdm import tqdm
    images = np.lib.format.open_memmap(path, mode="w+", dtype=np.uint8,
                                       shape=(len(draws), IMG, IMG, 3))
    del images                    # header and size on disk before any worker opens the file
    if ray is not None:
        workers = ray.actors
    # at least 4 tasks per worker, so that a small run is still spread over every worker
    step = max(1, min(CHUNK, math.ceil(len(draws) / (4 * workers))))
    tasks = [(a, draws[a:a + step]) for a in range(0, len(draws), step)]
    bar = tqdm(total=len(draws), desc=desc, unit="img", disable=not progress)
    got = [None] * len(draws)

    def done(start, chunk_infos):
        got[start:start + len(chunk_infos)] = chunk_infos
        bar.update(len(chunk_infos))

    try:
        t0 = fill_rows(path, ChunkRenderer, (render_fx, camera, cube), tasks, done, workers, ray)
    finally:
        bar.close()
    rate = len(draws) / max(time.perf_counter() - t0, 1e-9)
    if infos is not None:
        infos[:] = got
    return rate


def _cpus_per_renderer(render_fx):
    """CPUs one renderer occupies: Mitsuba's thread count for pbr, else one."""
    return render_fx.threads if isinstance(render_fx, regimes.MITSUBA_EFFECTS) else 1


def ray_connect(address="local", actors=None, render_fx=None):
    """The Ray session for --ray (the optional extra, requirements-ray.txt;
    infra.shards.ray_session): address "local" starts a local Ray, any other joins that
    cluster. actors: renderers per split (default: as many as the cluster's CPUs hold)."""
    try:
        import ray
    except ImportError:
        raise UserError("--ray needs the optional Ray extra: pip install -r requirements-ray.txt "
                        "(setup.sh installs it into .venv)")
    return ray_session(ray, address, actors, _cpus_per_renderer(render_fx))


def measure_rates(reg, seed, n, out_dir, worker_counts=(1, 2)):
    """img/s rendering the first n train images at each worker count (files discarded)."""
    draws = draw_split(reg, seed, "train", n)
    rates = {}
    for w in worker_counts:
        p = out_dir / f".bench{w}.npy"
        rates[str(w)] = round(render_images(scene_effects(reg), draws, p, w, progress=False), 2)
        p.unlink()
    return rates


def stream_description(reg, seed):
    out = {}
    for s, split in enumerate(SPLITS):
        if reg.per_image_streams:
            out[split] = f"image i: [{seed}, {reg.id}, {s}, i]"
        else:
            out[split] = [seed, reg.id, s]
    if isinstance(reg.pbr, regimes.WildEffects):
        out["extra"] = (f"table noise <image key> + [{regimes.PBR_NOISE_TAG}]; wood warp <image key> "
                        f"+ [{regimes.WILD_GRAIN_TAG}]; sensor noise <image key> + "
                        f"[{regimes.NOISE_TAG}]; Mitsuba's sampler seed drawn per image (params "
                        f"wild_seed); image key [seed, id, split, i]")
    elif reg.pbr is not None:
        out["extra"] = (f"table noise <image key> + [{regimes.PBR_NOISE_TAG}]; Mitsuba's sampler "
                        f"seed drawn per image (params pbr_seed); image key [seed, id, split, i]")
    elif reg.render or reg.camera:
        extra = "" if reg.per_image_streams else f"effects [{seed}, {reg.id}, split, i, {regimes.FX_TAG}]; "
        out["extra"] = (f"{extra}noise <image key> + [{regimes.NOISE_TAG}]; "
                        f"grain <image key> + [{regimes.GRAIN_TAG}]; image key [seed, id, split, i]")
    return out


def generate(regime, n_train=None, n_val=None, seed=0, data_dir=None, progress=True,
             workers=1, bench=0, quick=False, ray=None, camera=None, quick_n=None):
    """Render one regime (or robustness variant) into its data directory; returns
    (directory, {split: img/s}). quick: the quick-start subset of a regime with a
    Regime.quick_val (quick_n or quick_val of its val images drawn per commit by
    infra.quick_sample, no train split; meta "quick", "quick_indices", "quick_of").
    ray: None (local processes), "local" (a local Ray) or a Ray cluster address; workers
    then counts Ray actors (None = as many as the cluster's CPUs hold). camera: a
    common.CameraSpec for `top` (None = scene.xml's), recorded in meta.json."""
    reg = regimes.get(regime)
    if camera is not None and not camera.differences(DEFAULT_CAMERA):
        camera = None                    # the scene's own: the dataset is the usual one
    if camera is not None:
        if reg.pbr is not None:
            raise UserError("--camera renders MuJoCo regimes only (pbr's camera is render_pbr's)")
        render_camera(camera)            # refused before anything is rendered
        if data_dir is None:
            raise UserError("--camera renders another camera's images: give --data DIR "
                            "(data/<regime> holds the scene camera's)")
    quick_idx = None
    n_train = reg.n_train if n_train is None else n_train
    n_val = reg.n_val if n_val is None else n_val
    if quick:
        if not reg.quick_val:
            raise UserError(f"regime {regime!r} has no quick subset (regimes.Regime.quick_val)")
        if not reg.per_image_streams:
            raise UserError(f"regime {regime!r} draws its images from one sequential stream: "
                            f"a sample of them cannot be drawn alone")
        # which of the set's val images: drawn per commit (infra.quick_sample), so that a
        # check on the subset re-examines other images each time and a doctored row of the
        # tracked per-image answers cannot count on never being drawn
        quick_seed = quick_sample_seed()
        quick_idx = quick_sample(n_val, quick_n or reg.quick_val, quick_salt(regime, seed),
                                 quick_seed)
        quick_of = n_val
        n_train, n_val = 0, len(quick_idx)
    final = regime_dir(regime, data_dir)
    tmp = final.parent / f".{final.name}.tmp{os.getpid()}"
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
    except OSError as e:
        raise UserError(f"cannot create the dataset folder under {final.parent} "
                        f"({e.strerror or e})")
    session = None
    try:
        load = os.getloadavg()[0]
        bench_rates = measure_rates(reg, seed, bench, tmp) if bench else None
        if ray is not None:
            session = ray_connect(ray, workers, scene_effects(reg))
            workers = session.actors
        workers = workers or 1
        rates = {}
        for split, n in (("train", n_train), ("val", n_val)):
            if n == 0:
                continue
            if split == "val" and quick_idx is not None:
                # per-image streams: image i's draws depend on its key alone
                draws = [regimes.draw_image(reg, seed, split, int(i), None, geo=GEOMETRY)
                         for i in quick_idx]
            else:
                draws = draw_split(reg, seed, split, n)
            infos = []
            rates[split] = render_images(scene_effects(reg), draws, tmp / f"{split}_images.npy",
                                         workers, progress, f"{regime}/{split}", infos,
                                         ray=session, camera=camera, cube=reg.cube)
            for d, info in zip(draws, infos):
                if info:
                    d.update(info)
            np.save(tmp / f"{split}_labels.npy", labels_of(draws))
            np.savez(tmp / f"{split}_params.npz", **regimes.params_columns(draws))
        # what the runs were measured on; reproduce.sh compares it, not file dates
        content = data_content_sha256(tmp)
        meta = {"regime": regime, "regime_id": reg.id, "image_size": IMG, "px_per_m": px_per_m(IMG),
                "label_columns": LABEL_COLUMNS, "n_train": n_train, "n_val": n_val, "seed": seed,
                "seed_streams": stream_description(reg, seed), "record": reg.describe(),
                "mujoco": mujoco.__version__, "mujoco_gl": os.environ.get("MUJOCO_GL"),
                "workers": workers,
                "render_img_per_s": {k: round(v, 2 if reg.pbr else 1) for k, v in rates.items()},
                "load_avg_1min_at_start": round(load, 2), "env": environment_info(),
                "content_sha256": content}
        if quick:
            meta["quick"] = True        # a subset: tracked runs are not written from it
            # the subset's val images are these rows of the full set (of quick_of images)
            meta.update(quick_of=quick_of, quick_indices=[int(i) for i in quick_idx],
                        quick_seed=quick_seed)
        if camera is not None:          # only then: every other meta.json stays as it was
            meta.update(camera=camera.as_dict(), px_per_m=camera.px_per_m)
        if reg.pbr is not None:
            import drjit
            import mitsuba
            meta.update(mitsuba=mitsuba.__version__, drjit=drjit.__version__,
                        mitsuba_variant=reg.pbr.variant,
                        threads_per_worker=reg.pbr.threads,
                        # the CPU Dr.Jit compiled for: the host's, or a simulated one
                        pbr_llvm_target=os.environ.get("PBR_LLVM_TARGET") or "host")
        if session is not None:
            meta["ray"] = session.describe()
        if bench_rates:
            meta["render_img_per_s_by_workers"] = {"n": bench, "img_per_s": bench_rates}
        if regime in VARIANTS:
            meta["variant_of"] = VARIANTS[regime].base
        if regime in DETECTION_SETS:
            meta["variant_of"] = DETECTION_SETS[regime].base
        (tmp / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
        # swap the finished directory in; the old one is removed only after the new one is in place
        old = final.parent / f".{final.name}.old{os.getpid()}"
        if final.exists():
            os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
        if reg.quick_val and not quick and data_dir is None and seed == 0 and n_val == reg.n_val:
            write_val_hashes(regime)    # the full set of a quick regime: its tracked hashes
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, OSError):
            raise UserError(f"cannot write the dataset under {final.parent} ({e.strerror or e})")
        raise
    finally:
        if session is not None:
            session.close()
    return final, rates


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    what = ap.add_mutually_exclusive_group(required=True)
    what.add_argument("--regime", choices=REGIMES)
    what.add_argument("--variant", choices=[*VARIANTS, *DETECTION_SETS, "all"],
                      help="a robustness-table column (hard val + one effect), or all of them; "
                           "or a detection set (nocube: field without the cube; train and val)")
    ap.add_argument("--n", type=int, default=None, help="train images (default: the regime's, 12000)")
    ap.add_argument("--n-val", type=int, default=None, help="val images (default: the regime's, 2000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", type=Path, default=None, help="data root (default data/)")
    ap.add_argument("--workers", type=int, default=None,
                    help="render processes (output is identical; default 1); with --ray, Ray "
                         "actors (default: as many as the cluster's CPUs hold)")
    ap.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                    help="render on Ray (pip install -r requirements-ray.txt): no ADDRESS "
                         "starts a local Ray, an ADDRESS (host:port of a `ray start --head`) "
                         "joins that cluster; the output is the local run's, byte for byte")
    ap.add_argument("--bench", type=int, default=0, metavar="N",
                    help="first time N images at 1 and 2 workers, recorded in meta.json")
    ap.add_argument("--quick", action="store_true",
                    help="a regime with a quick subset (pbr): render only a sample of "
                         "Regime.quick_val of its val images, drawn per commit "
                         "(infra.quick_sample), no train split (the quick start); "
                         "nothing is done when the full set is already there")
    ap.add_argument("--quick-seed", type=int, default=None, metavar="N",
                    help="with --quick: the sample's seed (default: the checked-out commit's "
                         "hash, or $QUICK_SAMPLE_SEED)")
    ap.add_argument("--quick-n", type=int, default=None, metavar="K",
                    help="with --quick: sample K images (default the regime's quick_val)")
    ap.add_argument("--hashes", action="store_true",
                    help="render nothing: write the tracked per-image sha256 of the regime's "
                         "full val split on disk (out/<regime>_val_sha256.json)")
    ap.add_argument("--camera", type=Path, default=None, metavar="FILE",
                    help="a JSON camera (common.load_camera; predict.py --help shows the form): "
                         "render from it (its height and vertical FOV set on `top`); needs --data")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    camera = load_camera(args.camera) if args.camera is not None else None
    if args.hashes:
        if not args.regime or args.n is not None or args.n_val is not None:
            raise UserError("--hashes takes --regime (and --seed, --data) and no --n or --n-val")
        print(f"wrote {write_val_hashes(args.regime, args.data, seed=args.seed)}")
        return
    if (args.quick_seed is not None or args.quick_n is not None) and not args.quick:
        raise UserError("--quick-seed and --quick-n go with --quick")
    if args.quick:
        if not args.regime or args.n is not None:
            raise UserError("--quick takes --regime (and --seed, --n-val, --data: the set it "
                            "samples) and no --n")
        if args.quick_seed is not None:
            os.environ[QUICK_SEED_ENV] = str(args.quick_seed)
        reg = regimes.get(args.regime)
        n_full = reg.n_val if args.n_val is None else args.n_val
        if not reg.quick_val:
            raise UserError(f"regime {args.regime!r} has no quick subset (regimes.Regime.quick_val)")
        if args.quick_n is not None and args.quick_n < 1:
            raise UserError("--quick-n must be at least 1")
        want = quick_sample(n_full, args.quick_n or reg.quick_val,
                            quick_salt(args.regime, args.seed)).tolist()
        try:
            _, _, meta = load_split(args.regime, "val", args.data)
        except UserError:
            meta = None
        if meta is not None and meta.get("seed") == args.seed:
            if not meta.get("quick") and meta["n_val"] == n_full:
                print(f"{regime_dir(args.regime, args.data)} holds the full set ({meta['n_val']} "
                      f"val images), of which the quick subset is a sample: nothing to do")
                return
            if meta.get("quick_indices") == want and meta.get("quick_of") == n_full:
                print(f"{regime_dir(args.regime, args.data)} holds this commit's quick subset "
                      f"already: nothing to do")
                return
    if args.workers is not None and args.workers < 1:
        raise UserError("--workers must be at least 1")
    if args.bench < 0:
        raise UserError("--bench must be 0 or more")
    if args.ray is not None and args.bench:
        raise UserError("--bench times local workers: give it without --ray")
    if args.ray is None and args.workers is None:
        args.workers = 1
    if args.variant in DETECTION_SETS:
        if (args.n is not None and args.n < 1) or (args.n_val is not None and args.n_val < 1):
            raise UserError("--n and --n-val must be at least 1")
        names = [args.variant]
    elif args.variant:
        if args.n is not None:
            raise UserError("a variant has a val split only: give --n-val, not --n")
        if args.n_val is not None and args.n_val < 1:
            raise UserError("--n-val must be at least 1")
        names = list(VARIANTS) if args.variant == "all" else [args.variant]
    else:
        if (args.n is not None and args.n < 1) or (args.n_val is not None and args.n_val < 1):
            raise UserError("--n and --n-val must be at least 1")
        names = [args.regime]
    for name in names:
        out, rates = generate(name, args.n, args.n_val, args.seed, args.data,
                              not args.no_progress, args.workers, args.bench, args.quick,
                              ray=args.ray, camera=camera, quick_n=args.quick_n)
        meta = json.loads((out / "meta.json").read_text())
        where = (f"{meta['workers']} Ray actor(s) on {meta['ray']['nodes']} node(s)"
                 if "ray" in meta else f"{meta['workers']} worker(s)")
        print(f"wrote {out}: {meta['n_train']} train + {meta['n_val']} val images, "
              + ", ".join(f"{r:.0f} img/s ({s})" for s, r in rates.items())
              + f", {where}, MUJOCO_GL={os.environ.get('MUJOCO_GL')}")


if __name__ == "__main__":
    run_main(main)
