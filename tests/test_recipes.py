"""Named training recipes (methods.RECIPES): `python train.py --recipe KEY --seed S` is the
command each tracked network run was made with.

For every recipe and every seed it declares, the train.py config the recipe expands to is
compared field by field with the config the tracked run recorded in runs/<run>/metrics.json
("config"; runs trained before train.py recorded it are compared on the fields metrics.json
carries at top level), and the head's constructor arguments with the run's "model_args".
Options that describe the machine, not the recipe (threads, progress bar, data and output
folders), are not part of a recipe. Needs torch (train.py builds the model to validate);
no data, ~3 s.
"""
import dataclasses
import json

import pytest

import methods
import regimes
from common import RUNS_DIR

train = pytest.importorskip("train")

MACHINE = {"threads", "progress", "data", "out"}      # how a run was made, not what it is
OLD_UNSET = {int: 0, bool: False, float: 0.0, str: ""}   # "unset" head options, as recorded
                                                         # before train.py used None
# `python analyses/ablation.py --commands` before the recipes existed (commit 9359746): every
# ablation and field row's command, exactly
ABLATION_COMMANDS_BEFORE = """\
python train.py --regime hard --head softargmax --seed 0
python train.py --regime hard --head softargmax --seed 1 --tag s1
python train.py --regime hard --head softargmax --seed 2 --tag s2
python train.py --regime hard --head softargmax --bf16 --seed 0 --tag bf16
python train.py --regime hard --head softargmax --bf16 --n-train 24000 --seed 0 --tag n24k
python train.py --regime hard --head softargmax --bf16 --epochs 80 --seed 0 --tag e80
python train.py --regime hard --head softargmax --bf16 --n-train 48000 --seed 0 --tag n48k
python train.py --regime hard --head softargmax --bf16 --map-size 32 --seed 0 --tag map32
python train.py --regime hard --head softargmax --bf16 --coordconv --seed 0 --tag coord
python train.py --regime hard --head softargmax --bf16 --map-size 32 --n-train 24000 --epochs 30 --seed 0 --tag deploy
python train.py --regime hard --head softargmax --bf16 --map-size 32 --n-train 24000 --epochs 30 --seed 1 --tag deploy_s1
python train.py --regime hard --head softargmax --bf16 --map-size 32 --n-train 24000 --epochs 30 --seed 2 --tag deploy_s2
python train.py --regime field --head centre --bf16 --seed 0
python train.py --regime field --head centre --bf16 --n-train 24000 --seed 0 --tag n24k
python train.py --regime field --head centre --bf16 --n-train 24000 --seed 1 --tag n24k_s1
python train.py --regime field --head centre --bf16 --n-train 24000 --seed 2 --tag n24k_s2
"""

CASES = [(r.key, s) for r in methods.RECIPES.values() for s in r.seeds]


def effective_n_train(regime, n):
    return n or regimes.get(regime).n_train


def test_the_ablation_rows_expand_to_the_commands_they_were_trained_with():
    rows = methods.ROWS + methods.FIELD_ROWS
    got = [" ".join(["python", "train.py", *r.argv(s)]) for r in rows for s in r.seeds]
    assert "\n".join(got) + "\n" == ABLATION_COMMANDS_BEFORE


@pytest.mark.parametrize("key,seed", CASES, ids=[f"{k}-s{s}" for k, s in CASES])
def test_recipe_equals_the_tracked_runs_recorded_config(key, seed):
    recipe = methods.RECIPES[key]
    # the --recipe path and the expanded argument list give one config
    cfg = train.parse_config(["--recipe", key, "--seed", str(seed)])
    assert cfg == train.parse_config(recipe.argv(seed))
    run = methods.METHODS[recipe.method].run_dir(recipe.regime, recipe.tag_for(seed) or None)
    p = run / "metrics.json"
    if not p.exists():
        pytest.skip(f"{p} not tracked here")
    m = json.loads(p.read_text())
    assert (m["method"], m["regime"], m["seed"]) == (recipe.method, recipe.regime, seed)
    # a run saved before an option existed rebuilds with that option's default
    import model
    assert cfg.head_args() == model.model_args(recipe.head, **m["model_args"])
    assert (cfg.epochs, cfg.batch, cfg.lr) == (m["epochs"], m["batch"], m["lr"])
    assert effective_n_train(cfg.regime, cfg.n_train) == m["n_train"]
    recorded = m.get("config")
    if recorded is None:            # trained before train.py recorded its config
        return
    ours = vars(cfg)
    # an option added after the run was trained is absent from its config: ignored while
    # it keeps its default (a head option: unset, None; a shared one, such as --augment:
    # its declared default, which is what the older run trained with); any other field
    # missing, extra or moved is a layout change
    defaults = {f.name: f.default for f in dataclasses.fields(train.TrainConfig)}
    assert list(recorded) == [k for k in ours if k in recorded or ours[k] != defaults[k]], \
        "the config layout changed"
    for k, v in recorded.items():
        if k in MACHINE:
            continue
        if k == "n_train":          # 0 and 12000 both train on the regime's default 12 000
            assert effective_n_train(cfg.regime, ours[k]) == effective_n_train(cfg.regime, v)
        elif k in train.HEAD_OPTIONS and ours[k] is None:
            # unset; runs trained before None meant unset recorded it as 0 / False
            assert v in (None, OLD_UNSET[train.HEAD_OPTIONS[k][0]]), (k, v)
        else:
            assert ours[k] == v, (k, ours[k], v)


def test_options_after_a_recipe_override_it():
    cfg = train.parse_config(["--recipe", "deploy", "--seed", "1", "--epochs", "2",
                              "--threads", "1", "--tag", "mine"])
    assert (cfg.epochs, cfg.threads, cfg.tag, cfg.seed, cfg.map_size) == (2, 1, "mine", 1, 32)


def test_recipe_help_prints_the_expanded_arguments_first(capsys):
    with pytest.raises(SystemExit):
        train.parse_config(["--recipe", "deploy", "--seed", "1", "--help"])
    out = capsys.readouterr().out
    first = out.splitlines()[0]
    assert first == "--recipe expands to: python train.py " + " ".join(
        methods.RECIPES["deploy"].argv(1))
    assert "usage:" in out
    with pytest.raises(SystemExit):
        train.parse_config(["--help"])
    assert "expands to" not in capsys.readouterr().out


def test_every_registered_network_run_is_a_recipe():
    for m, regime in methods.registered_runs():
        if m.kind == "network":
            recipe, seed = methods.recipe_for(m.id, regime)
            assert recipe is not None and seed == 0, (m.id, regime)
            assert m.command(regime) == ["python", "train.py", "--recipe", recipe.key,
                                         "--seed", "0"]


def test_a_head_option_added_later_is_ignored_while_unset(monkeypatch):
    """A run's recorded config lacks options added after it was trained: the layout check
    keeps only the unset ones out (the same rule as the test above)."""
    recorded = {"n_train": 0, "map_size": 0, "keypoints": 0, "coordconv": False, "bf16": True}
    ours = {"n_train": 0, "map_size": None, "keypoints": None, "coordconv": None,
            "new_opt": None, "bf16": True}
    monkeypatch.setitem(train.HEAD_OPTIONS, "new_opt", (int, "", {}))
    kept = [k for k in ours if k in recorded or not (k in train.HEAD_OPTIONS and ours[k] is None)]
    assert kept == list(recorded)
    ours["new_opt"] = 3
    kept = [k for k in ours if k in recorded or not (k in train.HEAD_OPTIONS and ours[k] is None)]
    assert kept != list(recorded)


def test_head_options_unset_is_none_and_explicit_values_pass():
    base = ["--regime", "hard", "--head", "softargmax"]
    assert train.parse_config(base).head_args() == train.model_args("softargmax")
    cfg = train.parse_config(base + ["--no-coordconv", "--map-size", "32"])
    assert (cfg.coordconv, cfg.map_size, cfg.keypoints) == (False, 32, None)
    assert cfg.head_args()["coordconv"] is False
    assert train.parse_config(base + ["--coordconv"]).head_args()["coordconv"] is True


@dataclasses.dataclass
class Bad:
    sizes: tuple = dataclasses.field(default=(1, 2), metadata={"train_option": True})
    """a tuple: no train.py option type"""


def test_head_option_types_are_checked(monkeypatch):
    import model
    monkeypatch.setitem(model.HEADS, "bad", (None, Bad))
    with pytest.raises(TypeError, match="Bad.sizes is marked TRAIN_OPTION but has type tuple"):
        model.train_options()


def test_head_options_come_from_model_heads():
    import model
    for name in model.train_options():
        assert name in {f.name for f in train.dataclasses.fields(train.TrainConfig)}
    assert set(train.TrainConfig.__dataclass_fields__["head"].metadata["choices"]) == \
        set(model.HEADS)
    assert RUNS_DIR.is_dir()
