"""Where a stale stage runs: in this process (``local``) or on a Dask cluster (``dask``).

doit stays the judge of what is stale and records what succeeded; only the
execution of a stage's action moves.  With ``dask``, each doit task's action
submits :func:`sysid.pipeline.engine.execute` to a ``dask.distributed``
cluster and waits for its result, and doit runs up to ``workers`` such
actions at once in threads (``-P thread``), so the stages of one level run side
by side on the workers.  The stage writes its artifact itself, atomically, on
the filesystem the workers share with this process (one machine, or a shared
filesystem on a multi-node cluster).

A worker that dies mid-stage is replaced by Dask's nanny and the stage is
re-run on another worker (Dask's ``allowed_failures``); a stage that keeps
killing workers fails with one line naming it, and its previous artifact is
kept (the killed attempts leave only temporaries, removed by the next run).
"""

from __future__ import annotations

import contextlib
import io
import sys
from dataclasses import dataclass
from typing import Callable, Iterator

EXECUTORS = ("local", "dask")


@dataclass(frozen=True)
class ExecutorOptions:
    """How ``sysid run`` executes stale stages.

    Attributes
    ----------
    executor : {'local', 'dask'}
    scheduler : str or None, address of a running Dask scheduler (``tcp://host:8786``);
        None starts a ``LocalCluster`` for the run and stops it afterwards
    workers : int or None, worker processes of that LocalCluster, and stages run at
        once (default: 2)
    """

    executor: str = "local"
    scheduler: str | None = None
    workers: int | None = None

    def validated(self) -> "ExecutorOptions":
        from sysid.errors import PipelineError

        if self.executor not in EXECUTORS:
            raise PipelineError("executor", f"must be one of {', '.join(EXECUTORS)}, got {self.executor!r}")
        if self.workers is not None and (isinstance(self.workers, bool) or not isinstance(self.workers, int)
                                         or self.workers < 1):
            raise PipelineError("workers", f"must be a positive integer, got {self.workers!r}")
        if self.executor == "local" and (self.scheduler or self.workers):
            raise PipelineError("executor", "scheduler and workers need executor 'dask'")
        return self


def _remote(execute, stage, verbosity: int) -> tuple[bool, str, str]:
    """Run on a worker: the stage (``execute(stage, verbosity=0)``), with its output captured to send back."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        ok = execute(stage, verbosity=0)  # quiet: progress bars of a worker are not shown
    return ok, out.getvalue(), err.getvalue()


@contextlib.contextmanager
def dask_actions(options: ExecutorOptions, verbosity: int, execute: Callable) -> Iterator[tuple[Callable, int]]:
    """A doit action that executes a stage on the cluster, and how many may run at once.

    Yields ``(action, parallel)`` where ``action(stage) -> bool``.
    """
    from distributed import Client

    from sysid.errors import PipelineError
    from sysid.fleet.stage import local_cluster

    cluster = None
    try:
        if options.scheduler:
            client = Client(options.scheduler, timeout="10s")
        else:  # no statistical profiler on the workers: no one reads a profile
            cluster = local_cluster(options.workers or 2, {"distributed.worker.profile.enabled": False},
                                    silence_logs=50)
            client = Client(cluster)
    except OSError as exc:
        raise PipelineError(str(options.scheduler or "LocalCluster"), f"cannot reach the Dask scheduler ({exc})") from None
    n_workers = len(client.scheduler_info().get("workers", {})) or 1
    parallel = options.workers or n_workers
    if verbosity >= 1:
        where = options.scheduler or f"LocalCluster of {n_workers} worker processes"
        print(f"dask: executing on {where}", flush=True)

    def action(stage) -> bool:
        import time

        from distributed import KilledWorker

        t0 = time.perf_counter()
        if verbosity >= 1:
            print(f"   {stage.name:<24} running on dask ...", flush=True)
        future = client.submit(_remote, execute, stage, verbosity, pure=False, key=f"sysid-{stage.name}-{time.time_ns()}")
        try:
            ok, out, err = future.result()
        except KilledWorker:
            print(f"sysid run: stage {stage.name}: its Dask worker died on every attempt; previous artifact kept",
                  file=sys.stderr)
            return False
        except Exception as exc:  # the task raised on the worker (execute itself never should)
            print(f"sysid run: stage {stage.name}: failed on the Dask worker: {exc!r}", file=sys.stderr)
            return False
        if verbosity >= 2:
            sys.stdout.write(out)
        sys.stderr.write(err)
        if ok and verbosity >= 1:
            print(f"   {stage.name:<24} done in {time.perf_counter() - t0:.2f} s", flush=True)
        return ok

    try:
        yield action, parallel
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


__all__ = ["EXECUTORS", "ExecutorOptions", "dask_actions"]
