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
import json

import pytest

import methods
import regimes
from common import RUNS_DIR

train = pytest.importorskip("train")

MACHINE = {"threads", "progress", "data", "out"}      # how a run was made, not what it is
# `python ablation.py --commands` before the recipes existed (commit 9359746): every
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
    assert set(recorded) == set(ours), "the config layout changed"
    for k, v in recorded.items():
        if k in MACHINE:
            continue
        if k == "n_train":          # 0 and 12000 both train on the regime's default 12 000
            assert effective_n_train(cfg.regime, ours[k]) == effective_n_train(cfg.regime, v)
        else:
            assert ours[k] == v, (k, ours[k], v)


def test_options_after_a_recipe_override_it():
    cfg = train.parse_config(["--recipe", "deploy", "--seed", "1", "--epochs", "2",
                              "--threads", "1", "--tag", "mine"])
    assert (cfg.epochs, cfg.threads, cfg.tag, cfg.seed, cfg.map_size) == (2, 1, "mine", 1, 32)


def test_every_registered_network_run_is_a_recipe():
    for m, regime in methods.registered_runs():
        if m.kind == "network":
            recipe, seed = methods.recipe_for(m.id, regime)
            assert recipe is not None and seed == 0, (m.id, regime)
            assert m.command(regime) == ["python", "train.py", "--recipe", recipe.key,
                                         "--seed", "0"]


def test_head_options_come_from_model_heads():
    import model
    for name in model.train_options():
        assert name in {f.name for f in train.dataclasses.fields(train.TrainConfig)}
    assert set(train.TrainConfig.__dataclass_fields__["head"].metadata["choices"]) == \
        set(model.HEADS)
    assert RUNS_DIR.is_dir()
