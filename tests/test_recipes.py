"""Named training recipes (recipes.toml, read into methods.RECIPES): `python train.py --recipe
KEY --seed S` is the command each tracked network run was made with.

For every recipe and every seed it declares, the train.py config the recipe expands to is
compared field by field with the config the tracked run recorded in runs/<run>/metrics.json
("config"; runs trained before train.py recorded it are compared on the fields metrics.json
carries at top level), and the head's constructor arguments with the run's "model_args".
Options that describe the machine, not the recipe (threads, progress bar, data and output
folders), are not part of a recipe.

The table itself is recipes.toml (methods.load_recipes): its keys are what train.py --help
lists; a doctored copy (an unknown key, a missing one, a repeated recipe key, a wrong type) is
one line naming the recipe, and exit status 2 from the CLI. reproduce.sh's stamps: a recipe
edited in recipes.toml makes stale exactly the steps an edit of methods.py's table did (those
listing methods.py as an input; no train or export step), on a copy of the code. Needs torch
(train.py builds the model to validate); no data.
"""
import dataclasses
import json
import re
import shutil
import subprocess
import sys

import pytest

import methods
import regimes
from common import ROOT, RUNS_DIR, UserError
from infra import stamps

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
    # n_train counts every image trained on: the regime's and a mix's (--mix)
    assert effective_n_train(cfg.regime, cfg.n_train) + sum(k for _, k in cfg.mix_sources()) \
        == m["n_train"]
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


# --- recipes.toml: the table as data (methods.load_recipes) ---------------------------------
TOML = methods.RECIPES_FILE.read_text()


def test_the_table_is_recipes_toml_and_train_help_lists_its_keys():
    assert methods.load_recipes(methods.RECIPES_FILE) == methods.RECIPES
    assert list(methods.RECIPES) == ["seed", "bf16", "n24k", "e80", "n48k", "map32", "coord",
                                     "deploy", "field", "field_n24k", "flat", "easy",
                                     "deploy_aug", "pbr_ref", "looks"]
    r = subprocess.run([sys.executable, "train.py", "--help"], cwd=ROOT, capture_output=True,
                       text=True, check=True)
    assert "[--recipe {" + ",".join(methods.RECIPES) + "}]" in " ".join(r.stdout.split())
    # the defaults of an optional key, and a tuple for every array
    flat = methods.RECIPES["flat"]
    assert (flat.tag, flat.args, flat.seeds) == ("", (), (0,))
    assert methods.RECIPES["deploy"].seeds == (0, 1, 2) and \
        methods.RECIPES["deploy"].args[:3] == ("--bf16", "--map-size", "32")


# one doctoring of the real file per error, and the message after "recipes.toml: "
BAD = {
    "unknown key": (TOML.replace('key = "e80"\n', 'key = "e80"\nepoch = 80\n'),
                    "recipe 'e80': unknown key 'epoch' (known: key, name, method, regime, "
                    "tag, args, seeds, init)"),
    "missing key": (TOML.replace('key = "coord"\nname = "+ CoordConv input"\n',
                                 'key = "coord"\n'), "recipe 'coord': missing required key 'name'"),
    "duplicate": (TOML.replace('key = "n48k"', 'key = "n24k"'),
                  "recipe 'n24k': duplicate key: an earlier recipe has it"),
    "wrong type": (TOML.replace('seeds = [0, 1, 2]\n\n# --- the field', 'seeds = [0, "1"]\n\n'
                                '# --- the field'),
                   "recipe 'deploy': seeds must be an array of int, got [0, '1']"),
    "bool seed": (TOML.replace('key = "flat"\n', 'key = "flat"\nseeds = [true]\n'),
                  "recipe 'flat': seeds must be an array of int, got [True]"),
    "string args": (TOML.replace('args = ["--bf16"]\n', 'args = "--bf16"\n', 1),
                    "recipe 'bf16': args must be an array of str, got '--bf16'"),
    "no key": (TOML.replace('key = "easy"\n', 'key = 3\n'),
               "recipe #12: key must be a string, got 3"),
}


@pytest.mark.parametrize("case", BAD)
def test_a_bad_table_is_one_line_naming_the_recipe(case, tmp_path):
    text, want = BAD[case]
    assert text != TOML, "the doctoring found nothing to change"
    p = tmp_path / "recipes.toml"
    p.write_text(text)
    with pytest.raises(UserError) as e:
        methods.load_recipes(p)
    assert str(e.value) == f"{p}: {want}"


def test_a_bad_table_stops_every_cli_with_one_line_and_exit_2(tmp_path):
    """The table is read as a script imports methods, before its run_main listens: the
    registry's own CLI (and train.py, reproduce.sh's `methods.py steps`) stop with the line."""
    for f in [*ROOT.glob("*.py")]:
        shutil.copy(f, tmp_path / f.name)
    for folder in ("infra", "v3", "regime_families"):   # the packages methods.py imports
        shutil.copytree(ROOT / folder, tmp_path / folder, ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "recipes.toml").write_text(BAD["duplicate"][0])
    r = subprocess.run([sys.executable, "methods.py", "steps"], cwd=tmp_path,
                       capture_output=True, text=True)
    assert (r.returncode, r.stdout) == (2, "")
    assert r.stderr == f"error: recipes.toml: {BAD['duplicate'][1]}\n"


# --- reproduce.sh's stamps: a recipe change makes stale what it made stale in methods.py ----
def _listed_steps():
    """(name, command, inputs) of every step reproduce.sh lists with methods.py as an input
    (its `add` lines; a shell variable in the inputs left out), and of methods.py's train and
    export steps."""
    out = []
    for line in (ROOT / "reproduce.sh").read_text().splitlines():
        m = re.search(r'add "([^|]+)\|\d+\|[^|]+\|([^"]*) -- ([^"]*)"', line)
        if m and "methods.py" in m.group(2).split():
            out.append((m.group(1), m.group(3),
                        [w for w in m.group(2).split() if not w.startswith("$")]))
    for line in methods.steps(train=True):
        name, _secs, _out, rest = line.split("|", 3)
        ins, cmd = rest.split(" -- ", 1)
        out.append((name, cmd, ins.split()))
    return out


def test_recipes_toml_is_an_input_exactly_where_methods_py_is():
    steps = _listed_steps()
    assert any(n == "report" for n, _, _ in steps) and any(n.startswith("train ")
                                                           for n, _, _ in steps)
    for name, cmd, ins in steps:
        got = stamps.step_inputs(cmd, ins)
        assert ("recipes.toml" in got) == ("methods.py" in got), name


def test_a_changed_recipe_makes_stale_the_steps_its_methods_py_table_did(tmp_path):
    """On a copy of the repo's code: edit one recipe's arguments in recipes.toml and exactly
    the steps that list methods.py (report, figures, robustness...) change digest, as an edit
    of the table in methods.py did. A train or export step does not: its command names the
    recipe's key only and methods.py is not followed (infra/stamps.py _NOT_FOLLOWED), so a
    changed recipe never retrained a network by itself (tests above hold each recipe to its
    tracked run's recorded config instead)."""
    for f in [*ROOT.glob("*.py"), ROOT / "recipes.toml"]:
        shutil.copy(f, tmp_path / f.name)
    for d in ("infra", "analyses", "v3", "tools"):
        shutil.copytree(ROOT / d, tmp_path / d, ignore=shutil.ignore_patterns("__pycache__"))
    steps = _listed_steps()
    before = {n: stamps.step_digest(c, i, tmp_path) for n, c, i in steps}
    toml = tmp_path / "recipes.toml"
    edited = TOML.replace('"--n-train", "24000", "--epochs", "30"]\nseeds = [0, 1, 2]\n\n# --- '
                          'the field', '"--n-train", "24000", "--epochs", "31"]\nseeds = [0, 1, '
                          '2]\n\n# --- the field')
    assert edited != TOML
    toml.write_text(edited)
    after = {n: stamps.step_digest(c, i, tmp_path) for n, c, i in steps}
    stale = {n for n in before if before[n] != after[n]}
    assert stale == {n for n, _, ins in steps if "methods.py" in ins}
    assert not any(n.startswith(("train ", "export ")) for n in stale)
    # the same edit in the methods.py copy (a stand-in for the old table) reaches the same set
    toml.write_text(TOML)
    (tmp_path / "methods.py").write_text((ROOT / "methods.py").read_text() + "\n# edited\n")
    assert {n for n, c, i in steps if stamps.step_digest(c, i, tmp_path) != before[n]} == stale


def test_a_fine_tune_starts_from_its_base_recipes_run_at_the_same_seed():
    looks = methods.RECIPES["looks"]
    base = methods.RECIPES[looks.init]
    for seed in looks.seeds:
        argv = looks.argv(seed)
        start = argv[argv.index("--init") + 1]
        assert start == f"runs/{base.method}_{base.regime}" + (f"_{base.tag_for(seed)}" if base.tag_for(seed) else "")
        assert (ROOT / start / "final.pt").is_file()
    # a recipe without init trains from scratch: no --init in its arguments
    assert "--init" not in methods.RECIPES["deploy"].argv(1)
