"""v3: the classical method that knows the geometry (docs/v3.md); baseline_v3.py is its
pipeline step and predict.py's loaders, hybrid.py the hybrid method's step.

It predicts the whole image of the cube from the pose and the camera -- an exact
anti-aliased silhouette, the camera blur, the shadow, linear colours -- and moves the pose
until the prediction matches the picture. The modules, each importing only those above it:

  settings      V3Settings: the camera's response, the cube's edge radius, the camera and
                the blur bound, built once per regime and camera
  geometry      the camera's constants, the projected corners, the model's edges at a pose
  profile       the blurred pixel-square profile: how much of a pixel an edge covers
  shadow        the cube's shadow on the table
  band          the fitted pixels: a window around the model and the band near its edges
  faces         the face model: the colour field each visible face carries (flat, plane)
  gauss_newton  one step: the colours by least squares, then Gauss-Newton on the pose
  search        the blur search and the shadow search
  fit           the fit's phases from one start (fit_model)
  response      the camera response: decoding, and a gamma or a bent film curve estimated
                per image
  table         the table as a smooth colour field, and the masks of what does not fit it
  detect        detection: candidate blobs, each fitted, the best-explained one kept
  refine        the fit from someone else's start, verified where it lands
  score         how sure a finished answer is that a cube is there
  hybrid        the hybrid method's stages: a network's start, refine, v3's search

kernel_cache keeps numba's on-disk kernels true to these sources (one digest for the
package: a kernel calling another module's kernel is cached with it); it runs here, before
any module defines a kernel.
"""
from v3.kernel_cache import drop_stale_kernels

drop_stale_kernels()
