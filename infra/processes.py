"""How a step's process stops: a script's main() run with one-line errors and exit codes
(run_main), SIGTERM made a clean stop like Ctrl-C (Terminated), and a pool of worker
processes that is stopped with its parent (process_pool).

Every script, analysis and tool ends in `run_main(main)`; the render, the detection
analyses and tier 2's checks fan out through process_pool.
"""
import contextlib
import sys

from common import UserError


class Terminated(KeyboardInterrupt):
    """SIGTERM (`kill PID`, a job scheduler's stop) raised in the main thread: a subclass of
    KeyboardInterrupt, so every cleanup written for Ctrl-C (temporary files removed, render
    workers stopped) runs for it too."""


def _on_sigterm(signum, frame):
    raise Terminated()


def run_main(main):
    """Run a script's main() turning UserError into a one-line message and exit status 2,
    Ctrl-C into 'interrupted' (130) and SIGTERM into 'terminated' (143), each after the
    script's cleanup has run: without the handler SIGTERM ends Python at once, leaving
    temporary files and orphaned worker processes behind (a killed pbr render's workers went
    on rendering for minutes)."""
    import signal
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return main()
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except Terminated:
        print("terminated", file=sys.stderr)
        sys.exit(143)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)
    except SystemError as e:
        # a Ctrl-C that lands while numba loads or compiles a kernel surfaces as a SystemError
        # ("returned a result with an exception set") whose context is the KeyboardInterrupt
        stop = _interrupt_in(e)
        if stop is None:
            raise
        print("terminated" if isinstance(stop, Terminated) else "interrupted", file=sys.stderr)
        sys.exit(143 if isinstance(stop, Terminated) else 130)


def _interrupt_in(e):
    """The KeyboardInterrupt (or Terminated) in an exception's chain of causes, or None."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return e
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return None


@contextlib.contextmanager
def process_pool(workers, initializer=None, initargs=()):
    """A ProcessPoolExecutor of `workers` spawned processes (a fresh interpreter each: no GL
    or thread state is forked) that stops promptly: on any exception, Ctrl-C or SIGTERM
    (run_main's Terminated) its workers are terminated and its queued tasks cancelled,
    instead of `with ProcessPoolExecutor` waiting for every task already submitted."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    ex = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                             initializer=initializer, initargs=initargs)
    try:
        yield ex
    except BaseException:
        for p in list((ex._processes or {}).values()):   # no public API stops a busy worker
            p.terminate()
        ex.shutdown(wait=True, cancel_futures=True)
        raise
    ex.shutdown(wait=True)
