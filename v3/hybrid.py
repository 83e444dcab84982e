"""The hybrid method's stages (hybrid.py runs them; predict.py --method hybrid loads them
through baseline_v3.load_hybrid): an ONNX network's answer starts v3's refine, and v3's
candidate search answers where that fit diverges. Here, not in hybrid.py, because the
loader's module must import neither a script nor the registry (hybrid.py reads its default
start network from methods.py, which names the loader).
"""
import numpy as np

from common import (DEFAULT_CAMERA, RESPONSES, ort_outputs, ort_session, outputs_to_pose,
                    pixel_to_world, world_to_pixel)
from v3.detect import detect_v3
from v3.geometry import Camera
from v3.refine import refine
from v3.score import score_pose, score_v3
from v3.settings import V3Settings


class Hybrid:
    """The hybrid method (hybrid.py): an ONNX network finds the cube, refine() fits from its
    answer, detect_v3 searches where that fit diverges. predict(batch) -> (B, 3) poses.
    Counts per image: n, searched (the fit from the network's start diverged, v3's candidate
    search answered), fallbacks (the search found nothing either: the network's answer was
    kept). settings (V3Settings): v3's, whose response the network decodes too when it is a
    known curve (not `estimate`), and whose camera (spec; None = the scene's, which the
    network was trained on) carries the network's answer, read as the pixel it names in the
    training camera, back to the table (to_camera): the start v3 refines."""

    def __init__(self, model_path, threads=1, make="python export_onnx.py --regime R --head H",
                 settings=V3Settings(), score=False):
        self.settings = settings
        self.score = score                     # also keep v3's verdict (load_hybrid_scored)
        spec = settings.spec
        if spec is not None:
            Camera(spec.height, settings.edge_m, spec)   # refuses what v3 cannot model, first
        self.sess = ort_session(model_path, threads, make_cmd=make)
        self.n = self.searched = self.fallbacks = 0

    def __call__(self, batch):
        batch = np.asarray(batch)
        # the network decodes a known response too (common.to_nchw); under `estimate` it
        # starts from the camera's values as they are, and v3's fit decodes per image
        net = self.settings.response if self.settings.response in RESPONSES else "linear"
        raw = ort_outputs(self.sess, batch, response=net)
        return self.from_starts(batch, self.to_camera(outputs_to_pose(raw)))

    def to_camera(self, starts):
        """The network's poses (trained on the scene's camera) -> the same image positions
        seen through the settings' camera; yaw is kept (both cameras look straight down)."""
        spec = self.settings.spec
        if spec is None or not spec.differences(DEFAULT_CAMERA):
            return starts
        out = np.array(starts, np.float64)
        u, v = world_to_pixel(out[:, 0], out[:, 1], DEFAULT_CAMERA)
        out[:, 0], out[:, 1] = pixel_to_world(u, v, spec)
        return out

    def from_starts(self, batch, starts):
        """The second stage alone, from given starts (B, 3) [x_m, y_m, yaw_rad]."""
        out = np.array(starts, np.float64)
        # with score: v3's verdict on each answer (score_pose), for the scored loader: the
        # refined fit's, the search's winner's, 0 where only the network's answer is left
        self.last_scores = np.zeros(len(out))
        s = self.settings
        for i, (rgb, start) in enumerate(zip(batch, starts)):
            pose, info = refine(np.asarray(rgb), start, s)
            if not info.diverged:
                out[i] = pose
                if self.score:
                    self.last_scores[i] = score_pose(rgb, info.fit.pose, info.fit, info.miss,
                                                     s).score
                continue
            if self.score:
                found, verdict = score_v3(np.asarray(rgb), s)
            else:
                found, verdict = detect_v3(np.asarray(rgb), s), None
            if found is None:
                self.fallbacks += 1            # out[i] stays the network's answer
            else:
                out[i] = found
                if self.score:
                    self.last_scores[i] = verdict.score
                self.searched += 1
        self.n += len(batch)
        return out
