"""Rendering on Ray (`gen_dataset.py --ray`) writes the local run's bytes.

A local Ray with 2 CPUs (no dashboard) is started once for the module and shut down after it.
For hard (one sequential seed stream per split) and field (a stream per image, with render
and camera effects), a small split is rendered by local processes and by 2 Ray actors: every
array file must be byte-identical, and meta.json equal but for what describes the machine and
the run (render rates, load, versions of what the process imported, workers, the "ray"
record). A tiny pbr shard (3 path-traced val images, Mitsuba in each actor) likewise. One CLI
call (`--ray` with no address: the script starts and stops its own local Ray) runs first,
before the module's Ray exists.

Ray is an optional extra (requirements-ray.txt). Without it these tests skip, unless the
environment variable CI is set: CI installs the extra (setup.sh), so there a missing ray is a
failure, not a skip. Most of the cost is Ray's and the actors' start-up.
"""
import json
import os
from pathlib import Path

import pytest

from conftest import run_script

try:
    import ray
except ImportError:
    ray = None

# what describes the machine and the run, not the data (the arrays are compared byte for byte)
MEASURED = {"render_img_per_s", "load_avg_1min_at_start", "env", "workers", "ray"}


def require_ray():
    if ray is None:
        msg = "ray is not installed (pip install -r requirements-ray.txt; setup.sh does it)"
        if os.environ.get("CI"):
            pytest.fail(f"{msg}, and CI is set: CI must run the Ray test")
        pytest.skip(msg)


@pytest.fixture(scope="module")
def ray_session():
    require_ray()
    os.environ.setdefault("RAY_ACCEL_ENV_VAR_OVERRIDE_ON_ZERO", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray
    finally:
        ray.shutdown()


def assert_same_dataset(local, remote):
    names = sorted(p.name for p in Path(local).iterdir())
    assert names == sorted(p.name for p in Path(remote).iterdir())
    assert any(n.endswith("_images.npy") for n in names)
    for n in names:
        if n != "meta.json":
            assert (Path(local) / n).read_bytes() == (Path(remote) / n).read_bytes(), n
    a = json.loads((Path(local) / "meta.json").read_text())
    b = json.loads((Path(remote) / "meta.json").read_text())
    assert {k: v for k, v in a.items() if k not in MEASURED} == \
        {k: v for k, v in b.items() if k not in MEASURED}
    assert "ray" not in a and b["ray"]["actors"] == b["workers"]
    return b


def test_cli_ray_without_address_starts_a_local_ray_and_matches(tmp_path):
    require_ray()
    if ray.is_initialized():        # the CLI must start its own; keep one Ray at a time
        pytest.skip("a Ray session is already up in this process")
    args = ["gen_dataset.py", "--regime", "hard", "--n", 5, "--n-val", 3, "--no-progress"]
    run_script(*args, "--data", tmp_path / "local")
    r = run_script(*args, "--data", tmp_path / "ray", "--ray", "--workers", 2)
    assert "2 Ray actor(s) on 1 node(s)" in r.stdout
    meta = assert_same_dataset(tmp_path / "local" / "hard", tmp_path / "ray" / "hard")
    assert meta["ray"]["address"] == "local"


@pytest.mark.parametrize("regime", ["hard", "field"])
def test_a_ray_shard_is_the_local_run_byte_for_byte(ray_session, tmp_path, regime):
    import gen_dataset
    local, _ = gen_dataset.generate(regime, 6, 6, data_dir=tmp_path / "local", progress=False,
                                    workers=1)
    remote, _ = gen_dataset.generate(regime, 6, 6, data_dir=tmp_path / "ray", progress=False,
                                     workers=2, ray="local")
    meta = assert_same_dataset(local, remote)
    assert (meta["ray"]["actors"], meta["ray"]["cluster_cpus"]) == (2, 2)
    assert ray_session.is_initialized()      # a session the caller started stays up


def test_a_pbr_shard_is_the_local_run_byte_for_byte(ray_session, tmp_path):
    import gen_dataset
    local, _ = gen_dataset.generate("pbr", 0, 3, data_dir=tmp_path / "local", progress=False,
                                    workers=1)
    remote, _ = gen_dataset.generate("pbr", 0, 3, data_dir=tmp_path / "ray", progress=False,
                                     workers=2, ray="local")
    meta = assert_same_dataset(local, remote)
    assert meta["ray"]["actors"] == 2


def test_more_actors_than_the_cluster_has_cpus_is_a_user_error(ray_session, tmp_path):
    import gen_dataset
    from common import UserError
    with pytest.raises(UserError, match="need 3 CPUs"):
        gen_dataset.generate("hard", 2, 2, data_dir=tmp_path, progress=False, workers=3,
                             ray="local")
    assert not (tmp_path / "hard").exists()


def test_without_ray_installed_ray_is_one_line_and_exit_2(tmp_path):
    # sys.modules["ray"] = None makes `import ray` fail: the extra missing, as a user has it
    code = ("import sys\nsys.modules['ray'] = None\nimport gen_dataset\n"
            "from infra.processes import run_main\n"
            "run_main(lambda: gen_dataset.main(['--regime', 'hard', '--n', '1', "
            f"'--n-val', '1', '--ray', '--data', {str(tmp_path)!r}]))")
    r = run_script("-c", code, check=False)
    assert r.returncode == 2, r.stderr
    assert "pip install -r requirements-ray.txt" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "hard").exists()


def test_an_address_nothing_listens_on_is_one_line_and_exit_2_at_once(tmp_path):
    # ray.init retries an unreachable head for minutes; the probe refuses it in seconds
    require_ray()
    import socket
    with socket.socket() as s:               # a port that was free a moment ago: nobody listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = run_script("gen_dataset.py", "--regime", "hard", "--n", 1, "--n-val", 1, "--data",
                   tmp_path, "--ray", f"127.0.0.1:{port}", check=False, timeout=60)
    assert r.returncode == 2, r.stderr
    assert f"--ray 127.0.0.1:{port}: no Ray head answers there" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "hard").exists()
