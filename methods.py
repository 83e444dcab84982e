"""The method registry: every pose method is named once, here, and everything that iterates
over methods reads this file (report.py, plot_results.py, tools/check_claims.py, reproduce.sh,
predict.py).

A method id (cv_sat, cnn_softargmax, ...) is at once the run-directory prefix
(common.run_dir(id, regime, tag) = runs/<id>_<regime>[_<tag>]), the "method" field its
script writes into metrics.json, and the key of its row in the results table. A run
directory under runs/ that no record here (or a recipe, tracked_runs()) claims, and a
registered (method, regime) pair that has no run, are both errors in tools/check_claims.py; the
report warns about them. Nothing is skipped without a word.

API (stable; other scripts rely on exactly these names)
  METHODS                  dict id -> Method, in the results table's reading order
  Method fields            id, label (results table), short (figure legends), kind
                           ("classical" | "hybrid": re-run by tier 2, Method.rerun |
                           "network": made by a recipe, re-scored by tier 3),
                           script (argv tuple that makes the run; "--regime R" is appended,
                           and check_claims adds "--out DIR --no-progress [--data D]"),
                           export (networks: argv tuple of the ONNX export, else None),
                           regimes (tuple of regime names the method has a tracked run on;
                           None = every entry of common.REGIMES, so a new regime at once
                           requires that method's run), deps (extra input files for
                           reproduce.sh's up-to-date check), secs (expected seconds per run)
  Method.run_regimes()     the regimes it must have a run on, in common.REGIMES order
  Method.run_dir(regime, tag=None, runs_dir=None)
  Method.command(regime, tag=None), Method.export_command(regime)   argv lists ("python ...";
                           a network's command is its recipe's train.py --recipe KEY)
  registered_runs(methods=None, regimes=None)   [(Method, regime)] in table order
  RECIPES                  dict key -> Recipe (train.py --recipe KEY): every network run,
                           read from recipes.toml (load_recipes(path));
                           ROWS / FIELD_ROWS the ablation tables' rows, DEPLOYED / FIELD_NET
                           the deployed networks (NETWORK_BY_REGIME is built from them)
  tracked_runs()           [(method id, regime, tag)] every run a recipe declares
  variant_runs()           those of tracked_runs() that are not registered runs
  claimed_dirs()           {dir name: (Method, regime, tag)} for all of the above
  unclaimed_dirs(runs_dir=None)  directories under runs/ nobody claims (sorted names)
  PREDICTORS               dict predict.py --method name -> Predictor, in predict's order
  Predictor fields         name (the user-facing --method value: onnx, torch, cv-sat, ...),
                           method (its Method id: the run its default model file lives in),
                           loader ("module:function" of a module that does not import
                           this one; the function is called as function(path, threads,
                           make=CMD) -- make= only when model_file is set: the command that
                           re-makes that file, for its error messages -- and returns
                           predict(batch), batch = (B, 128, 128, 3) uint8 RGB -> (B, 3) float
                           [x_m, y_m, yaw_rad], a NaN row = nothing found; path is
                           model_path() or --model, None when model_file is None),
                           model_file (file inside the run dir it
                           reads, None = no file and --model refused), what (that file's
                           noun for error messages), made_by ("script" | "export": which
                           command makes model_file), tag (run tag of the default model)
  Predictor.load(path, threads, regime)  the one loading path: imports the loader, calls it
  Predictor.scored, .load_scored(path, threads, regime, camera, verify)   the scored loader
                           (verify: Predictor.verify's, v3's verification of the answers)
                           ("module:function", called like the loader) -> predict(batch) ->
                           (poses (B, 3), scores (B,) in [0, 1]); scored None = score 1
                           wherever the method answers
  ROBUSTNESS_ROWS, HOLDOUT_ROWS, DETECTION_ROWS, shown_rows(rows)   the headline tables' rows
                           are analyses/rows.py's (they read this registry, it never reads them)
  model_path(name, regime=PREDICT_REGIME, runs_dir=None)  default model file, or None
  make_command(name, regime=PREDICT_REGIME)     the command that makes that file (str)

How to add (docs/extending.md has the full list of files per kind; tests/test_extending.py
holds it to its word)
  * a classical method: its own script (writes common.run_dir(id, regime)/metrics.json with
    "method": id, e.g. through v1.detect.save_classical; takes --regime, --out, --data,
    --no-progress) plus one Method(...) entry below; for predict.py its loader in that same
    file and a Predictor entry. It runs on every regime (CLASSICAL_REGIMES = None).
  * a network head: its class and config in model.HEADS plus one _net(...) entry below and
    a [[recipe]] in recipes.toml per regime it is trained on (reproduce.sh trains
    `train.py --recipe KEY`).
  * a regime: its record in regimes.py. Classical methods run on it at once; a network only
    once its _net regimes tuple names it and a recipe trains it (by design: training costs
    minutes to hours).
  * a headline-table row: a [[recipe]] in recipes.toml (+ its key in ROWS / FIELD_ROWS)
    or a ShownRow in analyses/rows.py's ROBUSTNESS_ROWS / HOLDOUT_ROWS.

    python methods.py                # one line per registered method and its runs
    python methods.py steps [--train]   reproduce.sh's step lines (name|secs|out|inputs -- cmd)
Reads only recipes.toml on import; `steps` and the default listing print. Runtime < 1 s.
"""
import argparse
import dataclasses
import importlib
import sys
import typing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import common
import responses
from infra.processes import run_main
from v3.settings import V3Settings

PREDICT_REGIME = "hard"      # the regime whose runs predict.py's default model files come from
KINDS = ("classical", "hybrid", "network")
RERUN_KINDS = ("classical", "hybrid")     # re-run by check_claims tier 2 (networks: tier 3)


@dataclass(frozen=True)
class Method:
    id: str
    """registry id: run-dir prefix, metrics.json "method", table row key"""
    label: str
    """results-table label"""
    short: str
    """figure-legend name"""
    kind: str
    """"classical" (tier 2 re-runs it), "hybrid" (tier 2 re-runs it too, but it reads a
    trained network) or "network" (trained by a recipe; tier 3 re-scores its checkpoint)"""
    script: tuple
    """argv that makes its run, without --regime"""
    export: tuple = None
    """networks: argv of the ONNX export, without --regime"""
    regimes: tuple = None
    """regimes it has a tracked run on; None = every common.REGIMES entry"""
    deps: tuple = ()
    """files besides the script and common.py its run depends on (reproduce.sh)"""
    secs: int = 10
    """expected seconds to make one run on the reference 2-core machine (reproduce.sh)"""

    def run_regimes(self):
        if self.regimes is None:
            return tuple(common.REGIMES)
        unknown = [r for r in self.regimes if r not in common.REGIMES]
        if unknown:
            raise common.UserError(f"methods.py: {self.id} lists unregistered regime(s) "
                                   f"{', '.join(unknown)} (common.REGIMES: "
                                   f"{', '.join(common.REGIMES)})")
        return tuple(r for r in common.REGIMES if r in self.regimes)

    def run_dir(self, regime, tag=None, runs_dir=None):
        return common.run_dir(self.id, regime, tag, runs_dir)

    @property
    def rerun(self):
        """True when tier 2 re-runs it from its script (classical and hybrid methods)."""
        return self.kind in RERUN_KINDS

    def command(self, regime, tag=None):
        """argv that makes the run (a network's: its recipe's train.py command)."""
        if self.kind == "network":
            recipe, seed = recipe_for(self.id, regime, tag)
            if recipe is not None:
                return recipe.command(seed)
        return ["python", *self.script, "--regime", regime] + (["--tag", tag] if tag else [])

    def export_command(self, regime):
        return None if self.export is None else ["python", *self.export, "--regime", regime]


@dataclass(frozen=True)
class Predictor:
    name: str
    """predict.py --method value (user-facing; keep stable)"""
    method: str
    """Method id whose run holds the default model file"""
    loader: str
    """"module:function" (its module must not import methods); function(path, threads[,
    make=CMD]) -> predict(batch) -> (B, 3)"""
    model_file: str = None
    """file inside the run dir the loader reads; None = no model file"""
    what: str = ""
    """what that file is, for error messages"""
    made_by: str = "script"
    """"script" or "export": which of the method's commands writes model_file"""
    tag: str = None
    """run tag of the default model (None = the untagged run)"""
    by_regime: tuple = ()
    """((regime, method id, tag[, trained on]), ...): regimes whose default model comes from
    another run than (method, tag) -- the deployed network on hard, the field network on
    field, wild's many-looks net (a run of regime `trained on`, hard, not of wild)"""
    run_regime: str = None
    """regime of the run holding the default model whatever --regime says (None = --regime)"""
    response: bool = False
    """the loader models pixel values and the camera (v3 and the hybrid built on it): it
    takes one v3.settings.V3Settings as its keyword `settings`, built from --regime (its
    response, edge radius and blur bound) and predict.py --camera's common.CameraSpec;
    any other loader refuses a camera that differs (a network with decodes True in
    anything but the response)"""
    decodes: bool = False
    """the loader takes the camera's response (--regime's, or --camera's when its file gives
    one) as its keyword `response` and decodes it before the network (common.to_nchw): a
    network trained on MuJoCo's linear renders, shown another camera's tone curve. A method
    with response True has it in its settings"""
    scored: str = None
    """"module:function" of the scored loader: called like `loader`, it returns
    predict(batch) -> (poses (B, 3), scores (B,) in [0, 1]), the score being what the method
    knows about whether a cube is there (detected = score >= the threshold analyses/detection.py
    chose on train, out/detection.json); None = no score of its own (load_scored)"""
    verify: str = None
    """"module:function" of the scored loader predict.py --verify uses (called like
    `loader`): the method's answers scored by v3's verification at each (v3.score.verified)
    instead of its own score; None = --verify is refused"""
    threshold_of: str = None
    """the predictor whose analyses/detection.py rows give this one's default threshold when it has
    none of its own (torch: onnx's, the same network through another engine, scored alike)"""

    def source(self, regime):
        """(method id, run regime, tag) of the run holding the default model for regime. An
        evaluation-only regime (regimes.Regime.fit_regime set: pbr) on which the method has
        no registered run takes that regime's default (pbr: hard's deployed network, hard's
        k)."""
        for r, method, tag, *trained_on in self.by_regime:
            if r == regime:         # a 4th entry: the regime the run was trained on, if another
                return method, (trained_on[0] if trained_on else self.run_regime or regime), tag
        fit = common.get_regime(regime).fit_regime if regime in common.REGIMES else None
        if fit and regime not in METHODS[self.method].run_regimes():
            return self.source(fit)
        return self.method, self.run_regime or regime, self.tag

    def _loader_kw(self, regime, camera):
        """The keywords every loader of this predictor is called with. camera: predict.py
        --camera's common.CameraSpec (None = the scene's). A method that models the camera
        (response True: v3, the hybrid) gets `settings`, one V3Settings of --regime seen
        through that camera; every other one was made for the scene's camera (a network
        trained on its renders, v2's k calibrated there) and refuses any other, naming what
        differs. The camera's response is --regime's, replaced by the camera file's when
        that gives one: a method that decodes it (decodes True) gets it as `response`, one
        that models it has it in its settings."""
        kw = {"make": make_command(self.name, regime)} if self.model_file else {}
        diff = camera.differences(common.DEFAULT_CAMERA) if camera is not None else []
        if self.decodes:            # a response it decodes is no difference to it
            diff = [d for d in diff if not d.startswith("response ")]
        if diff and not self.response:
            raise common.UserError(
                f"--method {self.name} only knows the camera it was trained or calibrated "
                f"for; --camera differs in {', '.join(diff)} (that camera's value in "
                f"brackets): use --method cv-v3 or hybrid, which model the camera")
        if self.response or self.decodes:
            reg = common.get_regime(regime)
            kw.update(response=reg.response)
            if camera is not None and camera.response is not None:
                kw.update(response=camera.response)     # a file without one keeps the regime's
            # an unknown response (estimate) is the loader's to refuse: a network trained on
            # raw pixels takes it (common.network_response), one that decodes cannot
        if self.response:
            # v3 and the hybrid: one V3Settings, built once from the regime and the camera
            # (its response the one chosen above: the camera file's when it gives one)
            kw["settings"] = dataclasses.replace(V3Settings.for_regime(regime, camera),
                                                 response=kw.pop("response"))
        return kw

    def load(self, path, threads, regime=PREDICT_REGIME, camera=None):
        """The one loading path (predict.py, analyses/robustness.py, analyses/holdout.py): imports the loader
        and calls it; a loader that reads a model file is told the command that re-makes
        it for regime (it only words its error messages); camera as in _loader_kw."""
        return self._call(self.loader, path, threads, regime, camera)

    def load_scored(self, path, threads, regime=PREDICT_REGIME, camera=None, verify=False):
        """As load, through the scored loader: predict(batch) -> (poses, scores). A method
        without one (scored None) scores 1 wherever it answers and 0 where it found
        nothing: every answer is a detection, as before scores existed. verify: through
        the `verify` loader instead (predict.py --verify: v3's verification at each answer);
        a method without one refuses it."""
        if verify:
            if self.verify is None:
                raise common.UserError(f"--verify is for the networks (onnx, torch): --method "
                                       f"{self.name} scores its answers its own way")
            return self._call(self.verify, path, threads, regime, camera)
        if self.scored is None:
            plain = self.load(path, threads, regime, camera)

            def predict(batch):
                pose = np.asarray(plain(batch), np.float64)
                return pose, np.isfinite(pose).all(1).astype(np.float64)
            predict.description = getattr(plain, "description", self.name)
            return predict
        return self._call(self.scored, path, threads, regime, camera)

    def _call(self, spec, path, threads, regime, camera):
        """Import loader `spec` and call it. A package it needs that is not installed is a
        one-line error naming the package: the predict-only install (requirements-predict
        .txt) leaves out torch, which --method torch loads final.pt through."""
        kw = self._loader_kw(regime, camera)
        try:
            return load_callable(spec)(path, threads, **kw)
        except ModuleNotFoundError as e:
            top = (e.name or "").partition(".")[0]
            if not top or (common.ROOT / f"{top}.py").exists() or (common.ROOT / top).is_dir():
                raise                        # one of the repo's own modules: a bug, not an install
            raise common.UserError(f"--method {self.name} needs the package "
                                   f"{PIP_NAMES.get(top, top)}, which is not installed in this "
                                   f"Python: pip install -r requirements.txt (the full "
                                   f"install)") from None


def _rel(path):
    try:
        return str(Path(path).relative_to(common.ROOT))
    except ValueError:
        return str(path)


def _net(head, label, short, regimes, secs):
    """A network method; each of its runs is made by a recipe in RECIPES."""
    return Method(f"cnn_{head}", label, short, "network", ("train.py", "--head", head),
                  export=("export_onnx.py", "--head", head), regimes=regimes,
                  deps=("model.py",), secs=secs)


# --- training recipes: every network run there is, named once ---------------------------------
@dataclass(frozen=True)
class Recipe:
    """A named train.py recipe (`python train.py --recipe KEY --seed S`) and the runs it
    declares: one per seed, seed 0 at `tag`, seed k at <tag>_s<k> (s<k> for the untagged
    recipe). The ablation's rows, the field rows and the registered network runs are all
    recipes; check_claims requires every run a recipe declares (tracked_runs())."""
    key: str
    """train.py --recipe value"""
    name: str
    """row label in the ablation tables"""
    method: str
    """registry id of the network (cnn_<head>)"""
    regime: str
    """regime trained and scored on"""
    tag: str = ""
    """run-directory tag of seed 0 ('' = the untagged run)"""
    args: tuple[str, ...] = ()
    """train.py arguments beyond --regime --head --seed --tag"""
    seeds: tuple[int, ...] = (0,)
    """the seeds it has tracked runs of"""
    init: str = ""
    """a fine-tune: the recipe whose run at the same seed starts the weights (train.py --init;
    "" = trained from scratch)"""

    @property
    def head(self):
        return self.method.removeprefix("cnn_")

    def tag_for(self, seed):
        return self.tag if seed == 0 else (f"{self.tag}_s{seed}" if self.tag else f"s{seed}")

    def tags(self):
        return [self.tag_for(s) for s in self.seeds]

    def runs(self, runs_dir=None):
        return [common.run_dir(self.method, self.regime, t or None, runs_dir) for t in self.tags()]

    def argv(self, seed=0):
        """The train.py arguments the recipe stands for at one seed."""
        t = self.tag_for(seed)
        start = []
        if self.init:
            base = RECIPES[self.init]
            start = ["--init", _rel(common.run_dir(base.method, base.regime, base.tag_for(seed) or None))]
        return ["--regime", self.regime, "--head", self.head, *self.args, *start, "--seed", str(seed)] \
            + (["--tag", t] if t else [])

    def command(self, seed=0):
        return ["python", "train.py", "--recipe", self.key, "--seed", str(seed)]

    def commands(self):
        """The training command of every tracked seed (strings)."""
        return [" ".join(self.command(s)) for s in self.seeds]


RECIPES_FILE = common.ROOT / "recipes.toml"


def _type_problem(value, kind):
    """None when a TOML value fits a Recipe field (str; tuple[T, ...]: an array of T), else
    what it must be."""
    if kind is str:
        return None if isinstance(value, str) else "a string"
    item = typing.get_args(kind)[0]
    fits = isinstance(value, list) and all(type(x) is item for x in value)   # no bool for int
    return None if fits else f"an array of {item.__name__}"


def load_recipes(path=RECIPES_FILE):
    """{key: Recipe} from the TOML file at path: one [[recipe]] table per recipe, in file
    order, its keys Recipe's fields. An unknown key, a missing required one, a repeated recipe
    key or a value of the wrong type is a one-line common.UserError naming the recipe."""
    import tomllib
    name, out = _rel(path), {}
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise common.UserError(f"{name}: cannot read the recipes ({e})") from None
    if set(data) != {"recipe"} or not isinstance(data["recipe"], list):
        raise common.UserError(f"{name}: holds [[recipe]] tables and nothing else")
    hints = typing.get_type_hints(Recipe)
    required = [f.name for f in dataclasses.fields(Recipe) if f.default is dataclasses.MISSING]
    for i, e in enumerate(data["recipe"], 1):
        key = e.get("key")
        what = f"{name}: recipe {key!r}" if isinstance(key, str) else f"{name}: recipe #{i}"
        bad = ([f"unknown key {k!r} (known: {', '.join(hints)})" for k in e if k not in hints]
               + [f"missing required key {k!r}" for k in required if k not in e]
               + [f"{k} must be {_type_problem(v, hints[k])}, got {v!r}" for k, v in e.items()
                  if k in hints and _type_problem(v, hints[k])]
               + ["duplicate key: an earlier recipe has it"] * (key in out))
        if bad:
            raise common.UserError(f"{what}: {bad[0]}")
        out[key] = Recipe(**{k: tuple(v) if isinstance(v, list) else v for k, v in e.items()})
    return out


# The recipes are data (recipes.toml: the reasons for each beside it), read here, not in
# train.py: the registry must list the runs they declare without importing torch, and
# analyses/ablation.py, reproduce.sh (through `steps`), check_claims and predict's hints all
# read them from here; train.py only expands them. Read as a script imports the registry,
# before its run_main listens: a bad file is run_main's one line and exit status 2 here.
try:
    RECIPES = load_recipes()
except common.UserError as e:
    print(f"error: {e}", file=sys.stderr)
    raise SystemExit(2) from None
# what the ablation tables show, in order (analyses/ablation.py reads these)
ROWS = [RECIPES[k] for k in ("seed", "bf16", "n24k", "e80", "n48k", "map32", "coord", "deploy")]
FIELD_ROWS = [RECIPES["field"], RECIPES["field_n24k"]]
# the network each regime deploys: on hard the ablation's chosen net (seed 0), on field the
# field-trained centre head (seed 0); easy keeps its seed-recipe run
DEPLOYED, FIELD_NET = RECIPES["deploy"], RECIPES["field_n24k"]
FIELD_NET_METHOD, FIELD_NET_TAG = FIELD_NET.method, FIELD_NET.tag
FIELD_NETWORK = ("field", FIELD_NET_METHOD, FIELD_NET_TAG)    # (regime, method id, tag)
# wild's camera is one nobody knows (response `estimate`): the deployed net decodes a known
# curve and refuses it, so wild deploys the one network trained on raw pixels, the many-looks
# fine-tune (seed 0); it misses hard's 0.30 mm, so hard and pbr keep the deployed net
LOOKS = RECIPES["looks"]
NETWORK_BY_REGIME = (("hard", DEPLOYED.method, DEPLOYED.tag), FIELD_NETWORK,
                     ("wild", LOOKS.method, LOOKS.tag, LOOKS.regime))


def recipe_for(method, regime, tag=None):
    """(Recipe, seed) whose run is (method, regime, tag), or (None, None)."""
    for r in RECIPES.values():
        if (r.method, r.regime) == (method, regime):
            for s in r.seeds:
                if r.tag_for(s) == (tag or ""):
                    return r, s
    return None, None


def tracked_runs():
    """(method, regime, tag) of every run a recipe declares (check_claims claims these)."""
    return [(r.method, r.regime, t or None) for r in RECIPES.values() for t in r.tags()]


# A classical or hybrid method runs on every regime unless it says otherwise (regimes=None):
# a regime added to regimes.py is at once required of it (reproduce.sh makes the run and
# check_claims insists on it). A network names the regimes it is trained on: training costs
# minutes to hours, so a new regime reaches a network only when its tuple (and a recipe in
# RECIPES) name it. The hybrid starts from the field network: it runs on field, and on pbr
# (nothing is trained there; the field network and v3 both transfer, analyses/renderers.py).
CLASSICAL_REGIMES = None
_METHODS = [
    Method("cv_red", "OpenCV fixed red hue", "OpenCV red hue", "classical",
           ("baseline_cv.py", "--method", "red"), regimes=CLASSICAL_REGIMES, secs=5),
    Method("cv_sat", "OpenCV saturation", "OpenCV saturation", "classical",
           ("baseline_cv.py", "--method", "sat"), regimes=CLASSICAL_REGIMES, secs=5),
    Method("cv_v2", "v2 · OpenCV + 1 calibrated scalar", "v2 (+1 scalar)", "classical",
           ("baseline_v2.py", "--method", "sat"), regimes=CLASSICAL_REGIMES,
           deps=("baseline_cv.py",), secs=10),
    Method("cv_v3", "v3 · OpenCV + exact silhouette model, 0 learned params",
           "v3 (silhouette model)", "classical", ("baseline_v3.py",),
           regimes=CLASSICAL_REGIMES, deps=("baseline_cv.py",), secs=10),
    _net("flat", "CNN flatten head", "CNN flatten", ("hard",), 900),
    _net("softargmax", "CNN soft-argmax head", "CNN soft-argmax", ("easy", "hard"), 800),
    # the registered field run is the first field recipe (12 000 images, RECIPES["field"]);
    # the deployed one (24 000 images, the hybrid's start) is a declared variant
    _net("centre", "CNN centre head (peak, then windowed soft-argmax), 12 k images",
         "CNN centre head", ("field",), 900),
    # kind "hybrid": tier 2 re-runs it like a classical method, but it carries the start
    # network's learned weights (its metrics.json "params", the table's Params column)
    Method("hybrid", "hybrid · field CNN (24 k, deployed) finds, v3 model fit refines", "hybrid",
           "hybrid",
           ("hybrid.py",), regimes=("field", "pbr", "wild"),
           deps=("baseline_v3.py", _rel(common.run_dir(FIELD_NET_METHOD, "field", FIELD_NET_TAG)
                                         / "model.onnx")), secs=120),
]
METHODS = {m.id: m for m in _METHODS}

# scored: the networks score themselves (model.peak_score, their ONNX graph's second
# output), at the network's own speed; --verify (verify) scores their answer by v3's
# verification instead (v3.score.verified); v1 and v2 score their blob's shape
# (v1.detect.blob_score); v3 and the hybrid their fit (v3.score.score_pose)
_PREDICTORS = [
    Predictor("onnx", "cnn_softargmax", "common:load_onnx", "model.onnx", "ONNX model",
              "export", by_regime=NETWORK_BY_REGIME, decodes=True,
              scored="common:load_onnx_scored", verify="baseline_v3:load_onnx_verified"),
    Predictor("torch", "cnn_softargmax", "model:load_torch", "final.pt", "checkpoint",
              by_regime=NETWORK_BY_REGIME, decodes=True, scored="model:load_torch_scored",
              verify="baseline_v3:load_torch_verified", threshold_of="onnx"),
    Predictor("cv-red", "cv_red", "baseline_cv:load_cv_red",
              scored="baseline_cv:load_cv_red_scored"),
    Predictor("cv-sat", "cv_sat", "baseline_cv:load_cv_sat",
              scored="baseline_cv:load_cv_sat_scored"),
    Predictor("cv-v2", "cv_v2", "baseline_v2:load_cv_v2", "metrics.json", "calibration",
              scored="baseline_v2:load_cv_v2_scored"),
    Predictor("cv-v3", "cv_v3", "baseline_v3:load_cv_v3", response=True,
              scored="baseline_v3:load_cv_v3_scored"),
    # the hybrid always starts from the field-trained network: it is the one that finds the
    # cube among distractors, and on a plain table it finds it too
    Predictor("hybrid", FIELD_NET_METHOD, "baseline_v3:load_hybrid", "model.onnx",
              "starting network (ONNX model)", "export", tag=FIELD_NET_TAG, run_regime="field",
              response=True, scored="baseline_v3:load_hybrid_scored"),
]
PREDICTORS = {p.name: p for p in _PREDICTORS}


def _check_registry():
    """Import-time consistency: a typo here would otherwise surface as a missing run."""
    assert len(METHODS) == len(_METHODS), "duplicate method id in methods.py"
    assert len(PREDICTORS) == len(_PREDICTORS), "duplicate predictor name in methods.py"
    for m in _METHODS:
        assert m.kind in KINDS, m
        assert (m.export is not None) == (m.kind == "network"), m
    for p in _PREDICTORS:
        assert p.method in METHODS and ":" in p.loader, p
        assert p.made_by in ("script", "export"), p
        assert p.scored is None or ":" in p.scored, p
        assert p.verify is None or ":" in p.verify, p
    for r in RECIPES.values():
        assert r.method in METHODS and METHODS[r.method].kind == "network", r
        assert not r.init or (r.init in RECIPES and set(r.seeds) <= set(RECIPES[r.init].seeds)), r


_check_registry()


# --- runs ------------------------------------------------------------------------------------
def registered_runs(methods=None, regimes=None):
    """[(Method, regime)] every registered method has a run on, in table order (registry
    order, then common.REGIMES order), optionally restricted to some ids / regimes."""
    if methods is not None:
        unknown = sorted(set(methods) - set(METHODS))
        if unknown:
            raise common.UserError(f"unknown method id(s) {', '.join(unknown)} "
                                   f"(registered: {', '.join(METHODS)})")
    return [(m, r) for m in METHODS.values() if methods is None or m.id in methods
            for r in m.run_regimes() if regimes is None or r in regimes]


def variant_runs():
    """(method id, regime, tag) of the tagged runs the recipes declare (seeds, ablation
    rows), without the registered runs they also name."""
    registered = {(m.id, r, None) for m, r in registered_runs()}
    out = []
    for method, regime, tag in tracked_runs():
        if method not in METHODS:
            raise common.UserError(f"methods.tracked_runs() names method {method!r}, which "
                                   f"methods.py does not register")
        # a recipe's run may be a registered run itself (the seed recipe, seed 0)
        if (method, regime, tag or None) not in registered and \
                (method, regime, tag or None) not in out:
            out.append((method, regime, tag or None))
    return out


def claimed_dirs():
    """{run-dir name: (Method, regime, tag)} for every registered pair and declared variant."""
    claims = {m.run_dir(r).name: (m, r, None) for m, r in registered_runs()}
    for method, regime, tag in variant_runs():
        claims[common.run_dir(method, regime, tag).name] = (METHODS[method], regime, tag)
    return claims


def unclaimed_dirs(runs_dir=None):
    """Names of the directories under runs_dir that no registry entry or variant claims."""
    root = Path(runs_dir or common.RUNS_DIR)
    if not root.is_dir():
        return []
    claims = claimed_dirs()
    return sorted(p.name for p in root.iterdir() if p.is_dir() and p.name not in claims)


# --- predict.py ------------------------------------------------------------------------------
# import name -> pip package, where they differ (Predictor._call's message for a missing one)
PIP_NAMES = {"cv2": "opencv-python-headless", "PIL": "pillow"}


def load_callable(spec):
    """"module:function" -> the function (imported on first use, so that choosing one method
    never imports another's dependencies)."""
    module, _, attr = spec.partition(":")
    return getattr(importlib.import_module(module), attr)


def predictor(name):
    if name not in PREDICTORS:
        raise common.UserError(f"unknown method {name!r} (choose from {', '.join(PREDICTORS)})")
    return PREDICTORS[name]


def model_path(name, regime=PREDICT_REGIME, runs_dir=None):
    """The default model file of predict.py --method name, or None if it reads none."""
    p = predictor(name)
    if p.model_file is None:
        return None
    method, run_regime, tag = p.source(regime)
    return METHODS[method].run_dir(run_regime, tag, runs_dir) / p.model_file


def make_command(name, regime=PREDICT_REGIME):
    """The command that makes predict.py --method name's default model file (a string)."""
    p = predictor(name)
    method, run_regime, tag = p.source(regime)
    m = METHODS[method]
    if p.made_by == "export":
        return " ".join(m.export_command(run_regime) + (["--tag", tag] if tag else []))
    return " ".join(m.command(run_regime, tag))


# --- reproduce.sh ----------------------------------------------------------------------------
def steps(train=False):
    """reproduce.sh's step lines for every registered run, in table order:
    name|expected seconds|output|input files... -- command. A network's training step is
    listed only with train=True; its export step always (it re-measures latency), and so
    are the exports of the variants the recipes declare. Without train (the quick start)
    the runs on a regime with a quick subset (Regime.quick_val: pbr) are left out: the quick
    start renders only that subset, and check_claims tier 2 re-runs them on it against the
    tracked runs' first rows; the full run is reproduce's full mode."""
    lines, late = [], []
    quick = set(common.quick_regimes())
    for m, r in registered_runs():
        d = _rel(m.run_dir(r))
        fit = common.get_regime(r).fit_regime
        data = f"data/{r}/meta.json" + (f" data/{fit}/meta.json" if fit else "")
        if m.rerun:
            if r in quick and not train:
                continue
            ins = [m.script[0], *m.deps, "common.py", data]
            # a method that reads another run's file (the hybrid's start network) runs
            # after every export, the variants' included, so it never reads a stale one
            (late if any(x.startswith("runs/") for x in m.deps) else lines).append(
                f"{m.id} {r}|{m.secs}|{d}/metrics.json|{' '.join(ins)} -- "
                f"{' '.join(m.command(r))}")
            continue
        if train:
            ins = [m.script[0], *m.deps, "common.py", data]
            lines.append(f"train {m.id} {r}|{m.secs}|{d}/metrics.json|{' '.join(ins)} -- "
                         f"{' '.join(m.command(r))}")
        lines.append(_export_step(m, r, None))
    # the variants' checkpoints are re-exported too (tier 3 re-scores every one); training
    # them is the ablation's business: `python analyses/ablation.py --commands` (their recipes). One
    # on a quick-subset regime (pbr's in-domain reference) only in the full mode: its export
    # proves itself on the whole val split, which the quick start does not render
    lines += [_export_step(METHODS[mid], r, tag) for mid, r, tag in variant_runs()
              if train or r not in quick]
    return lines + late


def _export_step(m, regime, tag):
    d = _rel(m.run_dir(regime, tag))
    cmd = m.export_command(regime) + (["--tag", tag] if tag else [])
    return (f"export {d.split('/')[-1]}|30|{d}/onnx_report.json|{m.export[0]} {d}/final.pt "
            f"data/{regime}/meta.json -- {' '.join(cmd)}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("what", nargs="?", default="list", choices=("list", "steps"))
    ap.add_argument("--train", action="store_true", help="steps: include network training")
    args = ap.parse_args(argv)
    if args.what == "steps":
        print("\n".join(steps(args.train)))
        return
    for m in METHODS.values():
        print(f"{m.id:16s} {m.kind:9s} runs: {', '.join(m.run_dir(r).name for r in m.run_regimes())}"
              f"  ({' '.join(m.script)})")
    for p in PREDICTORS.values():
        print(f"predict --method {p.name:7s} -> {p.method} via {p.loader}"
              + (f", default {_rel(model_path(p.name))}" if p.model_file else ""))


if __name__ == "__main__":
    run_main(main)
