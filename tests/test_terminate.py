"""SIGTERM is a clean stop (infra.processes.run_main): a render killed with `kill PID` leaves
no temporary dataset folder and no worker process rendering on, and says 'terminated' (143).
Before, the signal ended the parent at once and its ProcessPool workers, re-parented to
init, rendered their queued chunks for minutes."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _children(pid):
    """The render workers among pid's children (multiprocessing's resource tracker, also a
    spawned child, is not one)."""
    try:
        kids = [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []
    out = []
    for k in kids:
        try:
            cmd = Path(f"/proc/{k}/cmdline").read_bytes()
        except OSError:
            continue
        if b"resource_tracker" not in cmd:
            out.append(k)
    return out


def _alive(pid):
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def test_sigterm_stops_the_render_workers_and_leaves_nothing(tmp_path):
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), OMP_NUM_THREADS="1")
    p = subprocess.Popen([sys.executable, "gen_dataset.py", "--regime", "hard", "--n", "40000",
                          "--n-val", "10", "--workers", "2", "--data", str(tmp_path),
                          "--no-progress"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    # signal once both workers exist and the temporary folder holds the image file
    while not (len(_children(p.pid)) >= 2
               and any(tmp_path.glob(".hard.tmp*/train_images.npy"))):
        assert p.poll() is None and time.time() - t0 < 120, p.stderr.read() if p.poll() else ""
        time.sleep(0.05)
    time.sleep(1.0)                               # mid-render, chunks queued behind
    workers = _children(p.pid)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143 and err.strip().splitlines()[-1] == "terminated", err
    assert list(tmp_path.iterdir()) == []         # no temporary folder, no dataset
    deadline = time.time() + 10
    while any(_alive(w) for w in workers) and time.time() < deadline:
        time.sleep(0.1)
    assert not [w for w in workers if _alive(w)], "render workers outlived their parent"


def _nap(s):
    time.sleep(s)
    return os.getpid()


def test_process_pool_stops_busy_workers_on_an_exception():
    """infra.processes.process_pool: an exception inside the block (SIGTERM arrives as one) stops
    workers busy on 30 s tasks at once; a plain `with ProcessPoolExecutor` would wait for
    every submitted task (2 x 30 s here)."""
    import pytest
    from infra.processes import process_pool
    t0 = time.time()
    with pytest.raises(RuntimeError):
        with process_pool(2) as ex:
            pids = list(ex.map(_nap, [0, 0]))
            futs = [ex.submit(_nap, 30) for _ in range(4)]
            time.sleep(0.5)
            raise RuntimeError("stop")
    assert time.time() - t0 < 10
    assert not [p for p in set(pids) if _alive(p)]
    assert all(f.cancelled() or f.done() for f in futs)
