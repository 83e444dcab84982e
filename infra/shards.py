"""An .npy's rows made in parallel: tasks of rows handed to workers that each hold one
renderer, in this process, in spawned local processes or in Ray actors (the optional extra,
requirements-ray.txt), each task's rows written into the file in place. A row depends on its
task alone, so the file holds the same bytes whatever ran it and in whatever order the tasks
finished (tests/test_regimes.py and tests/test_ray.py check it).

A renderer is a class, built once per worker as cls(*args), with
    render(start, items) -> (start, rows: an array of len(items) rows, [record per row])
    close()
gen_dataset.py's ChunkRenderer is the one there is: a MuJoCo or Mitsuba scene.

Ray is never imported here: the caller imports it (it says how to install the extra when
that fails) and hands the module to ray_session.
"""
import os
import time
from concurrent.futures import as_completed
from concurrent.futures.process import BrokenProcessPool

import numpy as np

from common import ROOT, UserError
from infra.processes import process_pool

# --- local workers -------------------------------------------------------------------------
_WORKER = None


def _init_worker(cls, args):
    global _WORKER
    import multiprocessing.util
    _WORKER = cls(*args)
    # a worker leaves through multiprocessing's exit path, not atexit: close the renderer there
    multiprocessing.util.Finalize(_WORKER, _WORKER.close, exitpriority=10)


def _ping(_):
    time.sleep(0.3)               # long enough that every worker gets one and is initialised
    return os.getpid()


def _write_rows(path, start, rows):
    """Rows start.. of the .npy at path (opened r+: workers share the file)."""
    images = np.load(path, mmap_mode="r+")
    images[start:start + len(rows)] = rows
    images.flush()
    del images


def _fill_chunk(path, start, items, worker=None):
    """Render items into rows start.. of the .npy at path; returns (start, [record per row])."""
    start, rows, records = (worker or _WORKER).render(start, items)
    _write_rows(path, start, rows)
    return start, records


def fill_rows(path, cls, args, tasks, done, workers=1, session=None):
    """Make every task's rows in the .npy at path (created by the caller, every row's place
    on disk): tasks [(start, items)], each made by a worker holding cls(*args); done(start,
    records) is called as each task's rows are in. session: a RaySession (ray_session) to
    run on its actors, else `workers` local processes (1: this one). Returns the
    perf_counter time at which every worker was up (a rate excludes start-up)."""
    path = str(path)
    if session is not None:
        return session.fill_rows(path, cls, args, tasks, done)
    if workers == 1:
        worker = cls(*args)
        try:
            t0 = time.perf_counter()
            for start, items in tasks:
                done(*_fill_chunk(path, start, items, worker))
        finally:
            worker.close()
        return t0
    # a fresh process per renderer (no GL state is forked); on a failure, Ctrl-C or SIGTERM
    # the workers are stopped at once, not after their chunks (a pbr chunk is minutes), and
    # the rest is not rendered first (process_pool)
    try:
        with process_pool(workers, _init_worker, (cls, args)) as ex:
            list(ex.map(_ping, range(workers)))
            t0 = time.perf_counter()
            for f in as_completed([ex.submit(_fill_chunk, path, start, items)
                                   for start, items in tasks]):
                done(*f.result())
    except BrokenProcessPool as e:      # a worker died (no GL, out of memory): say so
        raise UserError(f"a render worker process died ({e}); try --workers 1, "
                        f"which reports the underlying error")
    return t0


# --- Ray -------------------------------------------------------------------------------------
# what a cluster job need not upload as its working_dir: renders, the venv, runs, history
RAY_EXCLUDES = ["data/", ".venv/", "runs/", "out/", ".git/", "**/__pycache__/"]
# the worker environment a remote node must share for identical bytes: the GL backend picks
# the rasteriser, and one BLAS/OpenMP thread per renderer
RAY_ENV = ("MUJOCO_GL", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
RAY_PROBE_S = 5.0             # s: an address that accepts no connection in this long is refused


class _Actor:
    """One renderer in a Ray actor (ray.remote(...) of this class, in RaySession): a task's
    items in, its rows and records out. The rows travel back to the driver, which alone
    writes the file, so no worker needs the driver's disk."""

    def __init__(self, cls, args):
        self.worker = cls(*args)

    def ready(self):
        return os.getpid()

    def render(self, start, items):
        return self.worker.render(start, items)

    def close(self):
        self.worker.close()


class RaySession:
    """A Ray session to render on (ray_session): `actors` renderers of `cpus` CPUs each."""

    def __init__(self, ray, address, actors, started, cpus=1):
        self.ray, self.address, self.actors, self.started = ray, address, actors, started
        self.cpus = cpus

    def fill_rows(self, path, cls, args, tasks, done):
        """fill_rows on self.actors actors: each task's rows written into the .npy at path as
        they arrive, done(start, records) called; returns the perf_counter time at which
        every actor was up (the rate excludes start-up, as for local workers)."""
        ray = self.ray
        actor = ray.remote(num_cpus=self.cpus)(_Actor)
        actors = [actor.remote(cls, args) for _ in range(self.actors)]
        try:
            ray.get([a.ready.remote() for a in actors])
            t0 = time.perf_counter()
            images = np.load(path, mmap_mode="r+")
            pool = ray.util.ActorPool(actors)
            for start, chunk, records in pool.map_unordered(
                    lambda a, t: a.render.remote(*t), tasks):
                images[start:start + len(chunk)] = chunk
                done(start, records)
            images.flush()
            del images
            ray.get([a.close.remote() for a in actors])
        except ray.exceptions.RayError as e:   # a renderer died (no GL, out of memory)
            last = (str(e).strip().splitlines() or [""])[-1][:300]
            raise UserError(f"a Ray render actor failed ({type(e).__name__}: {last}); try "
                            f"without --ray, which reports the underlying error")
        finally:
            for a in actors:
                ray.kill(a)
        return t0

    def describe(self):
        ray = self.ray
        return {"address": self.address, "ray": ray.__version__, "actors": self.actors,
                "nodes": sum(1 for n in ray.nodes() if n.get("Alive")),
                "cluster_cpus": ray.cluster_resources().get("CPU", 0)}

    def close(self):
        if self.started:
            self.ray.shutdown()


def _probe_ray(address):
    """Refuse a cluster address nothing listens on, in one line: ray.init itself retries an
    unreachable head for minutes (warning every 30 s) before it gives up."""
    import socket
    host, _, port = address.rpartition(":")
    if address.startswith("ray://") or not port.isdigit():
        return                           # a Ray client URL or a bare host: Ray's own rules
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=RAY_PROBE_S).close()
    except OSError as e:
        raise UserError(f"--ray {address}: no Ray head answers there ({e.strerror or e}); start "
                        f"one with `ray start --head --port={port}` or check the address")


def ray_session(ray, address="local", actors=None, cpus=1):
    """A RaySession on the imported ray module: address "local" starts a local Ray (or uses
    the one this process already initialised: the tests' fixture), any other joins that
    cluster with this repo's code as the job's working_dir. actors: renderers (default: as
    many as the cluster's CPUs hold at `cpus` CPUs each)."""
    # Ray 2.52 warns on every init that it will stop overriding accelerator variables
    os.environ.setdefault("RAY_ACCEL_ENV_VAR_OVERRIDE_ON_ZERO", "0")
    started = not ray.is_initialized()
    if started:
        try:
            if address == "local":
                ray.init(include_dashboard=False, log_to_driver=False)
            else:
                _probe_ray(address)
                env = {k: os.environ[k] for k in RAY_ENV if k in os.environ}
                ray.init(address=address, log_to_driver=False, runtime_env={
                    "working_dir": str(ROOT), "excludes": RAY_EXCLUDES, "env_vars": env})
        except (ConnectionError, ValueError, RuntimeError) as e:
            raise UserError(f"cannot start or join Ray at {address!r} "
                            f"({(str(e).strip().splitlines() or [''])[0][:300]})")
    total = int(ray.cluster_resources().get("CPU", 0))
    n = actors or max(1, total // cpus)
    if n * cpus > total:
        if started:
            ray.shutdown()
        raise UserError(f"--workers {n} renderers need {n * cpus} CPUs; the Ray cluster at "
                        f"{address!r} has {total}")
    return RaySession(ray, address, n, started, cpus)
