"""The headline tables' rows: which predictors, and which trained runs of them, the analyses'
tables show (analyses/robustness.py, holdout.py, renderers.py, detection.py,
detection_holdout.py, pbr_holdout.py), each as predict.py runs it. A row names a predictor of
methods.PREDICTORS and, for a network, the recipe of methods.RECIPES whose run's model file it
loads; rows are checked against the registry on import.

  ShownRow                 label, predictor, recipe (None = the predictor's default model),
                           seeds (None = every seed the recipe has), optional (skipped while
                           its model file does not exist)
  ROBUSTNESS_ROWS, RENDERER_ROWS, HOLDOUT_ROWS[regime], DETECTION_ROWS   the tables' rows
  shown_rows(rows, runs_dir=None)   [(label, predictor, model file or None, regime)]
"""
from dataclasses import dataclass

import common
from methods import DEPLOYED, FIELD_NET, PREDICT_REGIME, PREDICTORS, RECIPES, model_path


@dataclass(frozen=True)
class ShownRow:
    """A row of the robustness or hold-out table: a predictor as predict.py runs it."""
    label: str
    """the row's label (its key in out/*.json); "{seed}" is replaced by the seed"""
    predictor: str
    """PREDICTORS name (predict.py --method)"""
    recipe: str = None
    """a network row: the RECIPES key whose run's model file it loads (None = the
    predictor's default model, methods.model_path)"""
    seeds: tuple = (0,)
    """the recipe's seeds shown, one row each; None = every seed the recipe has"""
    optional: bool = False
    """skip the row while its model file does not exist (not trained / exported yet)"""
    verify: bool = False
    """a network scored by v3's verification at its answer (predict.py --verify), not by
    its own score (analyses/detection.py's rows)"""


ROBUSTNESS_ROWS = (
    ShownRow("OpenCV saturation (v1)", "cv-sat"),
    ShownRow("v2 (+1 scalar)", "cv-v2"),
    ShownRow("v3 (robust silhouette fit)", "cv-v3"),
    ShownRow("CNN soft-argmax, seed recipe, hard-trained", "onnx", "seed"),
    ShownRow("CNN deployed (32² maps, 24 k), hard-trained", "onnx", DEPLOYED.key),
    ShownRow("CNN centre head (24 k), field-trained", "onnx", FIELD_NET.key, optional=True),
    ShownRow("hybrid: field CNN finds, v3 refines", "hybrid", optional=True),
)
# the cross-renderer table (analyses/renderers.py: hard, field, pbr val) shows the robustness rows,
# and the deployed recipe retrained with camera augmentation and trained on pbr,
# seed 0 each
RENDERER_ROWS = ROBUSTNESS_ROWS + (
    ShownRow("CNN deployed + camera augmentation, hard-trained", "onnx", "deploy_aug"),
    # the in-domain reference (seed 0): the same recipe trained on pbr itself
    ShownRow("CNN deployed recipe, pbr-trained (12 k, in-domain reference)", "onnx", "pbr_ref"),
    # the deployed net fine-tuned on many looks (recipes.toml "looks"), every seed: its raw
    # input takes any response, so it is the one network with a wild cell
    ShownRow("CNN many looks (seed {seed})", "onnx", "looks", seeds=None),
)
HOLDOUT_ROWS = {
    "hard": (ShownRow("CNN soft-argmax, seed recipe (seed 0)", "onnx", "seed"),
             ShownRow("CNN deployed (seed {seed})", "onnx", DEPLOYED.key, seeds=None),
             ShownRow("v3", "cv-v3")),
    "field": (ShownRow("OpenCV saturation (v1)", "cv-sat"),
              ShownRow("v3", "cv-v3"),
              ShownRow("CNN centre head, 24 k field images (seed {seed})", "onnx", FIELD_NET.key,
                       seeds=None, optional=True),
              ShownRow("hybrid (seed-0 24 k field net + v3)", "hybrid", FIELD_NET.key)),
}


# the detection table's rows (analyses/detection.py: false detections on nocube against
# recall on field, each at the threshold chosen on train); a row's key in out/detection.json
# is its label
DETECTION_ROWS = (
    ShownRow("OpenCV fixed red hue (v1)", "cv-red"),
    ShownRow("OpenCV saturation (v1)", "cv-sat"),
    ShownRow("v2 (+1 scalar)", "cv-v2"),
    ShownRow("v3 (silhouette fit)", "cv-v3"),
    ShownRow("CNN deployed (32² maps, 24 k), hard-trained", "onnx", DEPLOYED.key),
    ShownRow("CNN centre head (24 k), field-trained", "onnx", FIELD_NET.key),
    ShownRow("CNN deployed, hard-trained, --verify", "onnx", DEPLOYED.key, verify=True),
    ShownRow("CNN centre head, field-trained, --verify", "onnx", FIELD_NET.key, verify=True),
    ShownRow("hybrid: field CNN finds, v3 refines", "hybrid"),
    ShownRow("CNN many looks (seed 0)", "onnx", "looks"),
)


def shown_rows(rows, runs_dir=None):
    """[(label, predictor name, model file or None, regime)] of a headline table's
    ShownRows; the file is None where the predictor's default (or no file) is meant, and the
    regime (the row's recipe's, else PREDICT_REGIME) is the one to pass Predictor.load, so a
    missing or broken file's hint names the command of the right regime's model."""
    out = []
    for row in rows:
        recipe = RECIPES[row.recipe] if row.recipe else None
        seeds = (recipe.seeds if row.seeds is None else row.seeds) if recipe else (0,)
        for seed in seeds:
            path = None
            if recipe is not None:
                path = common.run_dir(recipe.method, recipe.regime, recipe.tag_for(seed) or None,
                                      runs_dir) / PREDICTORS[row.predictor].model_file
            needed = path if path is not None else model_path(row.predictor, runs_dir=runs_dir)
            if row.optional and needed is not None and not needed.exists():
                continue
            out.append((row.label.format(seed=seed), row.predictor, path,
                        recipe.regime if recipe is not None else PREDICT_REGIME))
    return out


def _check_rows():
    """Import-time consistency: a typo here would otherwise surface as a missing run."""
    for row in ROBUSTNESS_ROWS + DETECTION_ROWS + sum(HOLDOUT_ROWS.values(), ()):
        assert row.predictor in PREDICTORS and (row.recipe is None or row.recipe in RECIPES), row


_check_rows()
