"""The `pbr` and `wild` regimes' renderer: the project's scene drawn by Mitsuba 3, a path tracer.

Every other regime is drawn by MuJoCo's rasteriser, the renderer v3's forward model was
written for; this one is drawn by a physically based one, so that a method
scored on it is not scored on images made by its own assumptions. The scene is the same
geometry -- common.py's camera (CAM_HEIGHT, FOVY_DEG, IMG, optical axis at pixel index
(IMG - 1) / 2), cube (CUBE_HALF, resting on the z = 0 table of half size TABLE_HALF) --
with what a rasteriser does not have:
  * a rectangular area light (side drawn per image, facing down at hard's light position),
    its radiance divided by its area so the power does not depend on the size: a larger
    light only softens the shadow;
  * a uniform sky (constant environment) that fills the shadow;
  * a rough-plastic cube (GGX, alpha drawn): a diffuse body under a specular coat;
  * rounded edges (bevel radius drawn, 0 = sharp), a triangle mesh made here;
  * a smooth low-contrast noise texture on the table for half of the images;
  * path tracing at PbrEffects.spp samples per pixel through a Gaussian reconstruction
    filter, i.e. real integration noise and real soft shadows and interreflection;
  * a camera: automatic exposure (a percentile of the linear image to a fixed level) times
    the drawn exposure, the sRGB tone curve (responses.linear_to_srgb), rounding to uint8.
Colours: the drawn cube/table colours (hard's sampler, recorded as drawn) are display
values; the albedos rendered are responses.srgb_to_linear of them, so after the sRGB curve an
evenly lit surface shows roughly the drawn colour.

API
  set_variant(name=None)          select the Mitsuba variant (default DEFAULT_VARIANT); for
                                  an llvm variant, DRJIT_LIBLLVM_PATH is set from ldconfig
                                  when it is not set already
  rounded_box(half, radius, k)    (vertices, normals, faces) of a rounded box, numpy
  cube_mesh(x, y, yaw, bevel)     the same placed in the world (bottom face on z = 0)
  table_noise(key, contrast, scale_m)   (TEX, TEX) albedo multiplier, Michelson contrast c
  sensor_dict(mi, fx)             common.py's camera as a Mitsuba sensor dict
  render_square(fx, x, y, z, half, yaw)  linear image of an emitting square (calibration)
  PbrScene(fx)                    the renderer; a fresh Mitsuba scene per image:
      .render_linear(d)           (IMG, IMG, 3) float32 linear radiance of draw d
      .render_draw(d)             (uint8 image, {"auto_gain": g}) -- the regime's image
  auto_gain(linear, fx)           the automatic exposure's gain of a linear image
  expose(linear, exposure, fx)    linear -> uint8 through auto exposure and sRGB; + gain
The wild regime's (a regimes.WildEffects; its draws regime_families/wild.py):
  wood_grain(key, w, fx)          (TEX, TEX, 3) albedo multiplier of a wood table
  sun_light(w, fx)                (centre, side, radiance per unit irradiance) of the sun
  vignette_gain(size, strength)   the radial gain falloff
  wild_camera(linear, d, fx)      linear render -> (uint8 image, auto gain): its camera
  WildScene(fx)                   PbrScene for a WildEffects; .render_draw(d) as above

Reads and writes nothing. Mitsuba is imported on first use, so importing this module (and
gen_dataset.py) works without it.
"""
import math
import os
import re
import subprocess

import numpy as np

import common as C
import regimes as R
from responses import film_encode, linear_to_srgb, srgb_to_linear

DEFAULT_VARIANT = "llvm_ad_rgb"    # what regimes.PbrEffects names; chosen by measurement
BEVEL_STEPS = 4                    # arc segments of one 45-degree half of a rounded edge
_mi = None


def _find_libllvm():
    """The libLLVM .so of the highest major version that ldconfig knows, or None (Dr.Jit
    needs LLVM >= 15, and LLVM 15 fails on some of Mitsuba 3.9's kernels: use 16 or newer)."""
    try:
        out = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    libs = [line.split("=>")[-1].strip() for line in out.splitlines() if "libLLVM" in line]
    return max(libs, key=_llvm_version) if libs else None


def _llvm_version(path):
    """Major version in a libLLVM file name (libLLVM-15.so.1, libLLVM.so.19.1), 0 if none."""
    return int((re.findall(r"libLLVM[-.]?(?:so\.)?(\d+)", str(path)) or ["0"])[0])


def set_variant(name=None):
    """Import mitsuba and select `name` (default DEFAULT_VARIANT); returns the module."""
    global _mi
    name = name or DEFAULT_VARIANT
    if name.startswith("llvm") and "DRJIT_LIBLLVM_PATH" not in os.environ:
        lib = _find_libllvm()
        if lib is None or _llvm_version(lib) < 16:
            # LLVM 15 aborts the process on one of Mitsuba's kernels: refuse it up front
            raise C.UserError(f"Mitsuba's {name} needs a libLLVM >= 16 (found {lib}): "
                              "apt-get install libllvm19, or set DRJIT_LIBLLVM_PATH")
        os.environ["DRJIT_LIBLLVM_PATH"] = lib
    try:
        import mitsuba as mi
    except ImportError as e:
        raise C.UserError(f"the pbr regime needs Mitsuba 3 ({e}): pip install -r requirements.txt")
    if mi.variant() != name:
        mi.set_variant(name)
    if name.startswith("llvm"):
        _apply_llvm_target()
    _mi = mi
    return mi


LLVM_TARGET_ENV = "PBR_LLVM_TARGET"


def _drjit_core():
    import ctypes
    import drjit
    return ctypes.CDLL(os.path.join(os.path.dirname(drjit.__file__), "libdrjit-core.so"))


def llvm_target():
    """(target CPU, vector width) Dr.Jit compiles its LLVM kernels for: the host CPU unless
    PBR_LLVM_TARGET says otherwise."""
    import ctypes
    lib = _drjit_core()
    cpu, width = lib._Z19jit_llvm_target_cpuv, lib._Z21jit_llvm_vector_widthv
    cpu.restype, width.restype = ctypes.c_char_p, ctypes.c_uint32
    return cpu().decode(), int(width())


def _apply_llvm_target():
    """Another CPU, simulated: Dr.Jit JIT-compiles every kernel for the host CPU, so the pbr
    renders' last bits differ between CPUs (another vector width sums the samples of a pixel
    in another order). PBR_LLVM_TARGET="cpu[:features[:vector width]]" (LLVM's names, e.g.
    "haswell::8" for an AVX2 machine) makes this one compile as that CPU would, so the test
    command's tolerant path is exercised without a second machine. Dr.Jit 1.5 exposes the
    switch only in its C++ core (jit_llvm_set_target), hence ctypes."""
    spec = os.environ.get(LLVM_TARGET_ENV, "").strip()
    if not spec:
        return
    import ctypes
    cpu, _, rest = spec.partition(":")
    features, _, width = rest.partition(":")
    try:
        width = int(width or 8)
        if width not in (1, 2, 4, 8, 16) or not cpu:
            raise ValueError
    except ValueError:
        raise C.UserError(f"{LLVM_TARGET_ENV}={spec!r}: give cpu[:features[:vector width]] with "
                          f"a width of 1, 2, 4, 8 or 16 (e.g. haswell::8)")
    try:
        fn = _drjit_core()._Z19jit_llvm_set_targetPKcS0_j
    except (OSError, AttributeError) as e:
        raise C.UserError(f"{LLVM_TARGET_ENV}: this Dr.Jit build has no jit_llvm_set_target ({e})")
    fn.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_uint32]
    fn(cpu.encode(), features.encode(), width)


# --- geometry -----------------------------------------------------------------------------------
def _axis_samples(k):
    """One axis of a face's grid: (sign, tan(theta)) with theta the arc angle away from the
    face normal, 0 on the flat part, up to 45 degrees at the face's border (the adjacent
    face covers the other 45)."""
    t = np.tan(np.radians(np.linspace(0.0, 45.0, k + 1)))
    return [(-1.0, v) for v in t[::-1]] + [(1.0, v) for v in t]


def rounded_box(half, radius, k=BEVEL_STEPS):
    """A box of half edge `half` whose edges and corners are rounded with `radius`
    (0 <= radius <= half), centred on the origin: (V (n, 3), N (n, 3), F (m, 3) uint32).
    Each face is a (2k + 2)^2 grid; a vertex is inner + radius * n, n = normalize(tan_u,
    tan_v, 1) in the face frame and inner the corner of the box shrunk by radius. With
    radius 0 every bevel triangle has zero area and the faces are exactly the sharp box;
    normals on the flat part are the face normal exactly."""
    if not 0.0 <= radius <= half:
        raise ValueError(f"bevel radius {radius} outside [0, {half}]")
    b = half - radius
    s = _axis_samples(k)
    m = len(s)
    V, N, F = [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u_ax, v_ax = [a for a in range(3) if a != axis]
            base = len(V)
            for su, tu in s:
                for sv, tv in s:
                    n = np.zeros(3)
                    n[axis], n[u_ax], n[v_ax] = 1.0, su * tu, sv * tv
                    n = n / np.linalg.norm(n)
                    n[axis] *= sign
                    inner = np.zeros(3)
                    inner[axis], inner[u_ax], inner[v_ax] = sign * b, su * b, sv * b
                    V.append(inner + radius * n)
                    N.append(n)
            for i in range(m - 1):
                for j in range(m - 1):
                    a, b1, c, d = (base + i * m + j, base + i * m + j + 1,
                                   base + (i + 1) * m + j, base + (i + 1) * m + j + 1)
                    # counter-clockwise seen from outside: (u, v, axis) is right-handed
                    # for axis 1 only with the order swapped; flip by sign and axis
                    right = (u_ax, v_ax, axis) in ((0, 1, 2), (1, 2, 0), (2, 0, 1))
                    if (sign > 0) == right:
                        F += [(a, c, d), (a, d, b1)]
                    else:
                        F += [(a, d, c), (a, b1, d)]
    return np.array(V), np.array(N), np.array(F, dtype=np.uint32)


def cube_mesh(x, y, yaw, bevel, k=BEVEL_STEPS):
    """rounded_box placed at pose (x, y, yaw): centre at z = CUBE_HALF, rotated by +yaw."""
    V, N, F = rounded_box(C.CUBE_HALF, bevel, k)
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return V @ Rz.T + np.array([x, y, C.CUBE_HALF]), N @ Rz.T, F


def table_noise(key, contrast, scale_m, size=R.TEX_SIZE, tag=R.PBR_NOISE_TAG):
    """Smooth noise over the whole table as an albedo multiplier (size, size): white noise
    from stream key + [tag] (pbr's table: PBR_NOISE_TAG) blurred by a Gaussian of sigma scale_m (wrapped),
    then mapped linearly onto [1 - c, 1 + c], so its Michelson contrast is exactly c.
    Row 0 is the +y edge of the table, column 0 the -x edge (regimes.texel_centres)."""
    g = np.random.default_rng(list(key) + [tag]).standard_normal((size, size))
    sigma = scale_m / (2 * C.TABLE_HALF / size)          # in texels
    f = np.fft.fftfreq(size)
    H = np.exp(-2 * (math.pi * sigma) ** 2 * (f[:, None] ** 2 + f[None, :] ** 2))
    g = np.real(np.fft.ifft2(np.fft.fft2(g) * H))
    g = 2 * (g - g.min()) / (g.max() - g.min()) - 1.0
    return 1.0 + contrast * g


# --- the camera ---------------------------------------------------------------------------------
def auto_gain(linear, fx):
    """The automatic exposure's gain: the fx.auto_percentile-th percentile of the per-pixel
    max channel of a linear (H, W, 3) image, scaled to fx.auto_level."""
    ref = float(np.percentile(np.max(linear, axis=2), fx.auto_percentile))
    return fx.auto_level / max(ref, 1e-12)


def expose(linear, exposure, fx):
    """Linear radiance (H, W, 3) -> (uint8 image, auto gain): the fx.auto_percentile-th
    percentile of the per-pixel max channel is scaled to fx.auto_level, times the drawn
    exposure, then the sRGB curve and one rounding (values above 1 clip, like a sensor)."""
    gain = auto_gain(linear, fx)
    v = linear_to_srgb(np.clip(linear * (gain * exposure), 0.0, 1.0))
    return np.clip(np.rint(255.0 * v), 0, 255).astype(np.uint8), gain


# --- the scene ----------------------------------------------------------------------------------
def sensor_dict(mi, fx, size=C.IMG, spp=None):
    """common.py's camera `top` as a Mitsuba sensor: at CAM_HEIGHT looking down -z, FOVY_DEG
    vertical, size x size. Mitsuba's film puts pixel j's centre at continuous j + 0.5, so the
    optical axis (the film centre, size / 2) is pixel index (size - 1) / 2, as in common."""
    T = mi.ScalarTransform4f
    return {"type": "perspective", "fov": C.FOVY_DEG, "fov_axis": "y",
            "near_clip": 0.01, "far_clip": 10.0,
            # looking down -z with image up = +y, so image right = +x (test_pbr checks it)
            "to_world": T().look_at(origin=[0, 0, C.CAM_HEIGHT], target=[0, 0, 0], up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": size, "height": size, "pixel_format": "rgb",
                     "rfilter": {"type": fx.rfilter}},
            "sampler": {"type": "stratified", "sample_count": spp or fx.spp}}


def render_square(fx, x, y, z, half, yaw=0.0, spp=256, seed=0, size=C.IMG):
    """A calibration target: a horizontal square (half side `half`, centre (x, y, z), turned
    by yaw) that emits radiance 1 toward the camera, on black, through the regime's camera.
    Returns the linear (size, size) image: each pixel is the square's coverage under the
    reconstruction filter, so its sum is the projected area and its centroid the projected
    centre (test_pbr compares both with common.project_points)."""
    mi = set_variant(fx.variant)
    T = mi.ScalarTransform4f
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "direct"},
        "sensor": sensor_dict(mi, fx, size, spp),
        "square": {"type": "rectangle",
                   "to_world": T().translate([x, y, z]) @ T().rotate([0, 0, 1], math.degrees(yaw))
                   @ T().scale([half, half, 1.0]),
                   "emitter": {"type": "area", "radiance": 1.0}}})
    return np.array(mi.render(scene, seed=seed, spp=spp), dtype=np.float64)[:, :, 0]


# --- the scene ----------------------------------------------------------------------------------
class PbrScene:
    """The Mitsuba renderer for a regimes.PbrEffects record; render_draw(d) loads a scene,
    sets one image's draws (mesh, colours, light, sky, texture) through mi.traverse and
    renders it. The cube's BSDF is rough plastic, or diffuse when fx.matte."""

    def __init__(self, fx, size=C.IMG, variant=None):
        mi = set_variant(variant or fx.variant)
        import drjit
        drjit.set_thread_count(fx.threads)
        self.fx, self.size, self.mi = fx, size, mi
        self.colour_key = "cube.bsdf." + ("reflectance.value" if fx.matte else "diffuse_reflectance.value")
        self.scene = self.params = None

    def _load(self):
        """A new Mitsuba scene with placeholder values, and its parameters. Made afresh for
        every image: a scene's first render runs a kernel that holds its initial values as
        constants, and its floats differ slightly (~1e-4) from a re-parameterised scene's
        later renders, so re-using one scene would make image i's bytes depend on what the
        process drew before it, hence on the worker count. A fresh scene costs ~25 ms."""
        mi, fx, size = self.mi, self.fx, self.size
        T = mi.ScalarTransform4f
        cube_bsdf = ({"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.5] * 3}}
                     if fx.matte else
                     {"type": "roughplastic", "distribution": "ggx", "alpha": 0.1,
                      "diffuse_reflectance": {"type": "rgb", "value": [0.5] * 3}})
        V, N, F = cube_mesh(0.0, 0.0, 0.0, 0.0)
        props = mi.Properties()
        props["bsdf"] = mi.load_dict(cube_bsdf)
        mesh = mi.Mesh("cube", len(V), len(F), props=props, has_vertex_normals=True)
        mp = mi.traverse(mesh)
        # the buffers' own types: mi.Float is a plain float in a scalar variant
        self.FloatBuf, UIntBuf = type(mp["vertex_positions"]), type(mp["faces"])
        mp["faces"] = UIntBuf(F.ravel())
        mp["vertex_positions"] = self.FloatBuf(V.ravel().astype(np.float32))
        mp["vertex_normals"] = self.FloatBuf(N.ravel().astype(np.float32))
        mp.update()
        n = R.TEX_SIZE
        self.scene = mi.load_dict({
            "type": "scene",
            "integrator": {"type": "path", "max_depth": fx.max_depth, "rr_depth": fx.max_depth},
            "sensor": sensor_dict(mi, fx, size),
            "sky": {"type": "constant", "radiance": 0.3},
            "table": {"type": "rectangle", "to_world": T().scale([C.TABLE_HALF, C.TABLE_HALF, 1.0]),
                      "bsdf": {"type": "diffuse", "reflectance": {
                          "type": "bitmap", "bitmap": mi.Bitmap(np.full((n, n, 3), 0.5, np.float32)),
                          "raw": True, "filter_type": "bilinear", "wrap_mode": "clamp"}}},
            "light": {"type": "rectangle", "to_world": self._light_to_world((0.0, 0.0, 1.0), 0.1),
                      "emitter": {"type": "area", "radiance": 1.0}},
            "cube": mesh,
        })
        self.params = mi.traverse(self.scene)

    def _light_to_world(self, pos, side):
        T = self.mi.ScalarTransform4f
        # the rectangle spans [-1, 1]^2 in its plane, emitting toward +z: flip it to face down
        return T().translate(list(map(float, pos))) @ T().rotate([1, 0, 0], 180.0) @ \
            T().scale([side / 2, side / 2, 1.0])

    def _set_cube(self, d, q):
        """A fresh scene with draw d's cube set (mesh at the pose, colour, coat roughness from
        q, its "pbr" or "wild" entry); returns the table's linear colour (3,)."""
        self._load()
        mi, p = self.mi, self.params
        V, N, _ = cube_mesh(d["x"], d["y"], d["yaw"], q["bevel_m"])
        p["cube.vertex_positions"] = self.FloatBuf(V.ravel().astype(np.float32))
        p["cube.vertex_normals"] = self.FloatBuf(N.ravel().astype(np.float32))
        p[self.colour_key] = mi.Color3f(*map(float, srgb_to_linear(np.asarray(d["cube_rgba"][:3]))))
        if not self.fx.matte:
            p["cube.bsdf.alpha"] = float(q["alpha"])
        return srgb_to_linear(np.asarray(d["table_rgba"][:3], np.float64))

    def set_draw(self, d):
        """A fresh scene holding one image's draws (regimes.draw_image with a "pbr" entry)."""
        q = d["pbr"]
        table = self._set_cube(d, q)
        mi, p = self.mi, self.params
        mult = (table_noise(d["key"], q["texture_contrast"], q["texture_scale_m"])
                if q["textured"] else np.ones((R.TEX_SIZE, R.TEX_SIZE)))
        p["table.bsdf.reflectance.data"] = mi.TensorXf((mult[:, :, None] * table).astype(np.float32))
        side = q["light_side_m"]
        p["light.to_world"] = self._light_to_world(d["light_pos"], side)
        # radiance / area: the power, and so the irradiance far from the light, is set by
        # light_diffuse alone (E = L A / d^2 below a small light), not by the light's size
        p["light.emitter.radiance.value"] = float(self.fx.light_irradiance_1m * d["light_diffuse"] / side ** 2)
        p["sky.radiance.value"] = float(q["sky"])
        p.update()

    def render_linear(self, d, spp=None):
        """(size, size, 3) float32 linear RGB of draw d; the sampler seed is d["pbr"]["seed"]."""
        self.set_draw(d)
        img = self.mi.render(self.scene, seed=int(d["pbr"]["seed"]), spp=spp or self.fx.spp)
        return np.array(img, dtype=np.float32)

    def render_draw(self, d):
        """The regime's image of draw d: (uint8 (size, size, 3), {"auto_gain": g})."""
        img, gain = expose(self.render_linear(d), d["pbr"]["exposure"], self.fx)
        return img, {"auto_gain": gain}

    def close(self):
        pass


# --- the wild regime (regime_families/wild.py: its draws) ------------------------------------------
# render_pbr's scene with a harder look, to measure on. What it changes from pbr:
#   * the light is pbr's square area light at hard's light position, or a sun: a square area
#     light far away (WildEffects.sun_distance_m) facing the origin from a drawn elevation and
#     azimuth, of the solid angle of a disc of the drawn angular diameter, its radiance set so
#     its irradiance (normal to it) is light_irradiance_1m x light_diffuse whatever its size;
#     the uniform sky fills the shadow under either; direct light only (WildEffects.max_depth);
#   * the cube's GGX roughness reaches near-mirror coats (log-uniform alpha);
#   * the table is plain, pbr's smooth noise, or wood (wood_grain);
#   * the camera (wild_camera), in this order on the linear render: the automatic exposure x a
#     drawn exposure, a white-balance gain per channel, vignetting, sensor noise (variance
#     I/g + read^2 in 8-bit-scaled linear units, from <image key> + [NOISE_TAG]), a film curve
#     drawn per image (responses.film_encode: sRGB, a power law, Hable's or the ACES fit's S
#     curve, highlight desaturation), rounding to uint8, JPEG on half of the images.


def wood_grain(key, w, fx):
    """A wood table's albedo multiplier (TEX, TEX, 3), row 0 the table's +y edge and column 0
    its -x edge (as render_pbr.table_noise): rings of period w["wood_period_m"] around a
    centre w["wood_centre_m"] from the table centre in direction w["wood_angle"], their phase
    warped by fx.wood_warp periods of smooth noise (stream <key> + [WILD_GRAIN_TAG]); the ring
    profile ((1 + sin) / 2)^3 keeps the dark late-wood lines thin. Dark lines reach
    (1 - c) / (1 + c) of the bright wood (Michelson contrast c on the mean channel), deeper
    in blue than in red by fx.wood_tint, so they are browner."""
    t, _ = R.texel_centres(C.TABLE_HALF)
    X, Y = t[None, :], -t[:, None]
    cx = w["wood_centre_m"] * math.cos(w["wood_angle"])
    cy = w["wood_centre_m"] * math.sin(w["wood_angle"])
    warp = table_noise(key, 1.0, fx.wood_warp_scale_m, tag=R.WILD_GRAIN_TAG) - 1.0
    phase = np.hypot(X - cx, Y - cy) / w["wood_period_m"] + fx.wood_warp * warp
    v = ((1.0 + np.sin(2 * math.pi * phase)) / 2.0) ** 3
    c = w["wood_contrast"]
    tint = np.asarray(fx.wood_tint) / np.mean(fx.wood_tint)
    return np.clip(1.0 - (2 * c / (1 + c)) * v[:, :, None] * tint, 0.0, None)


def sun_light(w, fx):
    """The sun of draws w as render_pbr's square light: (centre (3,), side m, radiance). A
    disc of angular diameter theta subtends the projected solid angle pi sin^2(theta / 2); the
    square at distance D has that solid angle (side D sqrt of it), and radiance E / it gives
    the irradiance E = light_irradiance_1m x light_diffuse normal to the sun (set by the caller)."""
    el, az = math.radians(w["sun_elevation_deg"]), math.radians(w["sun_azimuth_deg"])
    direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    omega = math.pi * math.sin(math.radians(w["sun_diameter_deg"]) / 2) ** 2
    return fx.sun_distance_m * direction, fx.sun_distance_m * math.sqrt(omega), 1.0 / omega


def vignette_gain(size, strength):
    """(size, size) gain 1 - strength (r / r_corner)^2, r from the optical axis (common's
    principal point): 1 at the centre, 1 - strength at the corner pixels' centres."""
    u = np.arange(size) - (size - 1) / 2.0
    r2 = u[None, :] ** 2 + u[:, None] ** 2
    return 1.0 - strength * r2 / r2.max()


def wild_camera(linear, d, fx):
    """The wild camera on a linear render (module docstring, in that order): (uint8, auto gain)."""
    w = d["wild"]
    gain = auto_gain(linear, fx)
    x = np.asarray(linear, np.float64) * (gain * w["exposure"]) * np.asarray(w["wb"])
    x = x * vignette_gain(x.shape[0], w["vignette"])[:, :, None]
    x8 = 255.0 * x                       # the noise model's units: 8-bit levels, linear
    std = np.sqrt(np.maximum(x8, 0.0) / w["noise_gain"] + w["read_noise"] ** 2)
    x8 = x8 + std * np.random.default_rng(list(d["key"]) + [R.NOISE_TAG]).standard_normal(x8.shape)
    v = film_encode(np.clip(x8 / 255.0, 0.0, 1.0), w["curve"])     # clips like a sensor
    out = np.clip(np.rint(255.0 * v), 0, 255).astype(np.uint8)
    return R.jpeg_roundtrip(out, w["jpeg_quality"]), gain


class WildScene(PbrScene):
    """render_pbr.PbrScene for a regimes.WildEffects: the same fresh scene per image (cube
    mesh, table bitmap, square light, sky), set from a wild draw, and the wild camera."""

    def set_draw(self, d):
        w = d["wild"]
        table = self._set_cube(d, w)
        mi, p = self.mi, self.params
        n = R.TEX_SIZE
        if w["table_kind"] == "noise":
            mult = table_noise(d["key"], w["texture_contrast"], w["texture_scale_m"])[:, :, None]
        elif w["table_kind"] == "wood":
            mult = wood_grain(d["key"], w, self.fx)
        else:
            mult = np.ones((n, n, 1))
        p["table.bsdf.reflectance.data"] = mi.TensorXf((mult * table).astype(np.float32))
        power = self.fx.light_irradiance_1m * d["light_diffuse"]
        if w["light_kind"] == "sun":
            pos, side, per_irradiance = sun_light(w, self.fx)
            T = mi.ScalarTransform4f
            # the square's emitting side (+z) turned to face the table centre
            p["light.to_world"] = (T().look_at(origin=list(map(float, pos)), target=[0, 0, 0],
                                               up=[0, 0, 1]) @ T().scale([side / 2, side / 2, 1.0]))
            p["light.emitter.radiance.value"] = float(power * per_irradiance)
        else:                            # pbr's light: radiance / area, as render_pbr.set_draw
            side = w["light_side_m"]
            p["light.to_world"] = self._light_to_world(d["light_pos"], side)
            p["light.emitter.radiance.value"] = float(power / side ** 2)
        p["sky.radiance.value"] = float(w["sky"])
        p.update()

    def render_linear(self, d, spp=None):
        """(size, size, 3) float32 linear RGB of draw d; the sampler seed is d["wild"]["seed"]."""
        self.set_draw(d)
        img = self.mi.render(self.scene, seed=int(d["wild"]["seed"]), spp=spp or self.fx.spp)
        return np.array(img, dtype=np.float32)

    def render_draw(self, d):
        """The regime's image of draw d: (uint8 (size, size, 3), {"auto_gain": g})."""
        img, gain = wild_camera(self.render_linear(d), d, self.fx)
        return img, {"auto_gain": gain}
