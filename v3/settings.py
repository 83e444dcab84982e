"""What v3 is told about the camera and the cube, in one value: V3Settings.

Everything else v3 uses is a module constant beside the code that reads it; these are the
values that differ between regimes and cameras, and a fit, a detection, a refinement and
a score all take them together. Build them once, from the regime and the camera
(V3Settings.for_regime), and hand the one object on.
"""
from dataclasses import dataclass
from typing import Optional

from common import CameraSpec, get_regime


@dataclass(frozen=True)
class V3Settings:
    """v3's per-regime and per-camera settings (docs/v3.md, "What was chosen on what").
    Frozen and hashable: one value per run, safe as a default argument and a cache key."""
    response: str = "linear"
    """the camera response the fit decodes the image through (a common.RESPONSES name, or
    responses.ESTIMATED_RESPONSE: a gamma read from each image); regimes.Regime.response. Not
    chosen on data but the camera's own curve: pbr's camera applies sRGB"""
    edge_m: float = 0.0
    """the cube's edge radius the model assumes (m; 0 = sharp, MuJoCo's box, the old code
    path); regimes.Regime.edge_radius_m. pbr's 0.75 mm was chosen on the first 200 pbr
    train images, of five candidates, by the lowest median"""
    spec: Optional[CameraSpec] = None
    """the camera (common.CameraSpec; None = the scene's): the set's recorded one, or
    predict.py --camera's. Not chosen: the geometry the images were rendered through"""
    blur_max_px: Optional[float] = None
    """the widest camera blur the fit may estimate (Gaussian sigma, px; None = SIGMA_MAX_PX
    and the whole SIGMA_GRID, the old path); regimes.Regime.blur_max_px. pbr's 1.8 px was
    chosen on pbr train, of the bounds 0.6, 1.2 and 1.8 px, by the least summed relative
    median and p95"""
    robust: bool = True
    """the fit's Cauchy re-weighting (docs/v3.md, "Robust loss"; False: plain least squares,
    a reference for the tests). Its constant ROBUST_C is set by Gaussian efficiency, not on
    data"""
    fit_blur: bool = True
    """the fit estimates the blur (a blur search, then tau in the exact steps; False: the
    unblurred model). Not chosen on data: a camera's blur is part of its image"""
    face_model: str = "flat"
    """each visible face's colour field in the fit's steps (v3.faces.FACE_MODELS):
    "flat", the table and the top face a plane and each wall one colour (the old path,
    every regime's); "plane", each wall also a ramp along it; "quad", the top face a quadric,
    for a glossy coat's highlight under a high light. Measured on train images only (glossy
    high-light dev renders, pbr, hard and wild train; docs/v3.md, "The face model"): quad
    gains a little on the glossy renders, plane nothing; no regime chooses either yet"""

    @classmethod
    def for_regime(cls, regime, camera=None):
        """The settings of a regime (its name or its regimes.Regime) seen through `camera`
        (a common.CameraSpec; None = the scene's): the regime's response, edge radius and
        blur bound."""
        reg = get_regime(regime) if isinstance(regime, str) else regime
        return cls(response=reg.response, edge_m=reg.edge_radius_m, spec=camera,
                   blur_max_px=reg.blur_max_px)
