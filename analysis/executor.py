"""The executor layer: run independent tasks in this process, on a local Dask cluster or on a remote one.

Campaigns (Monte Carlo units, frequency-response points, envelope cases) are lists of independent tasks
``fn(shared, task) → result``: ``shared`` is one picklable object every task needs (e.g. the serialised
CasADi kernel of :mod:`analysis.montecarlo`), sent to each worker once; ``task`` is small (a chunk of
parameter vectors).  Results come back in completion order through a callback, so the caller can write
each to disk as it arrives (and resume an interrupted campaign).

Three executors share one interface (:meth:`Executor.map`):

``InProcess``       the tasks one after another in this process (no dependency);
``LocalProcesses``  a pool of K forked worker processes on this machine, no dependency, with an optional
                    per-task wall-clock timeout (the worker is killed and replaced, the task reported
                    through ``on_failure``) and the same for a worker that dies mid-task;
``Dask``          a ``dask.distributed`` client: a ``LocalCluster`` sized to the machine (one
                  single-threaded worker process per core; ``workers=K`` to choose), or an existing
                  scheduler (``scheduler="tcp://HOST:PORT"``) with as many workers on as many machines as
                  it has.  A worker that dies mid-task loses nothing: the scheduler re-runs its tasks on
                  the remaining workers.

Dask is an optional extra (``pip install -e '.[cluster]'``) imported only when asked for:
:func:`make_executor` raises one clear ``ValueError`` when it is missing or the scheduler cannot be
reached, before any work is started.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import time

__all__ = ["Executor", "InProcess", "LocalProcesses", "DaskExecutor", "make_executor", "DASK_MISSING"]

DASK_MISSING = ("dask.distributed is not installed: --workers and --scheduler need it "
                "(pip install 'ehsa[cluster]'; from a checkout: pip install -e '.[cluster]')")


class Executor:
    """Interface: ``map(fn, shared, tasks, on_result, on_failure=None)``; ``close()``; a context manager.

    ``on_result(i, result)`` is called for each task ``i`` as it completes.  ``on_failure(i, why,
    runtime_s) → result``, where an executor supports it (:class:`LocalProcesses`), turns a task whose
    worker died or timed out into a result record; without it such a task raises ``RuntimeError``.
    """

    name = "executor"
    n_workers = 1

    def map(self, fn, shared, tasks, on_result, on_failure=None):
        raise NotImplementedError

    def close(self):
        pass

    def describe(self) -> dict:
        return {"executor": self.name, "workers": self.n_workers}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class InProcess(Executor):
    """The tasks in order, in this process."""

    name = "in-process"

    def map(self, fn, shared, tasks, on_result, on_failure=None):
        for i, task in enumerate(tasks):
            on_result(i, fn(shared, task))


def _serve(conn, fn, shared):
    """Worker loop of :class:`LocalProcesses`: (i, task) in, (i, fn(shared, task)) out, None to stop."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    while True:
        try:
            item = conn.recv()
        except EOFError:
            return
        if item is None:
            return
        i, task = item
        conn.send((i, fn(shared, task)))


class _Proc:
    def __init__(self, ctx, fn, shared):
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child, fn, shared), daemon=True)
        self.proc.start()
        child.close()
        self.task = None
        self.started = 0.0

    def submit(self, i, task):
        self.task = i
        self.started = time.perf_counter()
        self.conn.send((i, task))

    def stop(self, kill=False):
        try:
            if kill:
                self.proc.kill()
            else:
                self.conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(timeout=5)
        self.conn.close()


class LocalProcesses(Executor):
    """Tasks over ``processes`` worker processes of this machine (forked where available, else spawned).

    Parameters
    ----------
    processes : int
        Worker processes (≥ 1).
    timeout : float, optional
        Wall-clock seconds a task may run; past it the worker is killed and replaced and the task is
        reported through ``on_failure`` ("timed out after … s of wall clock").  None: no limit.

    ``fn`` and ``shared`` reach the workers when they start (inherited by fork, pickled by spawn); each
    task is pickled through a pipe.  A worker that dies mid-task (crash, OOM kill) is replaced and its
    task reported through ``on_failure`` -- it is not re-run (a deterministic crash would repeat).
    """

    name = "local-processes"

    def __init__(self, processes: int = 2, timeout: float | None = None):
        if not isinstance(processes, int) or processes < 1:
            raise ValueError(f"processes = {processes!r} must be a positive integer")
        if timeout is not None and not timeout > 0:
            raise ValueError(f"timeout = {timeout!r} must be positive (seconds) or None")
        self.n_workers = processes
        self.timeout = timeout

    def map(self, fn, shared, tasks, on_result, on_failure=None):
        tasks = list(tasks)
        if not tasks:
            return
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        pending = list(range(len(tasks)))[::-1]
        workers = [_Proc(ctx, fn, shared) for _ in range(min(self.n_workers, len(tasks)))]

        def failed(i, why, runtime):
            if on_failure is None:
                raise RuntimeError(f"task {i}: {why}")
            return on_failure(i, why, runtime)

        try:
            for w in workers:
                if pending:
                    i = pending.pop()
                    w.submit(i, tasks[i])
            while any(w.task is not None for w in workers):
                busy = [w for w in workers if w.task is not None]
                ready = mp.connection.wait([w.conn for w in busy], timeout=0.2)
                now = time.perf_counter()
                for k, w in enumerate(workers):
                    if w.task is None:
                        continue
                    i, rec, restart = w.task, None, False
                    if w.conn in ready:
                        try:
                            _, rec = w.conn.recv()
                        except (EOFError, OSError) as exc:      # the worker died (crash, OOM kill)
                            rec = failed(i, f"worker process died ({type(exc).__name__})", now - w.started)
                            restart = True
                    elif self.timeout is not None and now - w.started > self.timeout:
                        rec = failed(i, f"timed out after {self.timeout:g} s of wall clock", now - w.started)
                        restart = True
                    elif not w.proc.is_alive():
                        rec = failed(i, f"worker process died (exit code {w.proc.exitcode})", now - w.started)
                        restart = True
                    else:
                        continue
                    if restart:
                        w.stop(kill=True)
                        w = workers[k] = _Proc(ctx, fn, shared)
                    w.task = None
                    on_result(i, rec)
                    if pending:
                        j = pending.pop()
                        w.submit(j, tasks[j])
        finally:
            for w in workers:
                w.stop(kill=w.task is not None)


def _import_distributed():
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ValueError(DASK_MISSING) from None
    return distributed


class DaskExecutor(Executor):
    """Tasks on a Dask cluster: a new local one (``scheduler=None``) or an existing scheduler.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler, ``tcp://HOST:PORT``.
    workers : int, optional
        Worker processes of the local cluster (default: one per core).  Ignored with ``scheduler``.
    timeout : float
        Seconds to wait for the scheduler to answer (and for the first worker).
    retries : int
        Re-runs of a task that raised (a worker that *dies* is handled by the scheduler itself, which
        moves its tasks to the others).
    """

    def __init__(self, scheduler: str | None = None, workers: int | None = None, timeout: float = 10.0,
                 retries: int = 2):
        _import_distributed()
        import logging

        from distributed import Client, LocalCluster
        self.cluster = None
        self.retries = int(retries)
        if scheduler is None:
            n = int(workers) if workers else max(1, os.cpu_count() or 1)
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                        dashboard_address=":0", silence_logs=logging.ERROR)
            self.client = Client(self.cluster, timeout=timeout)
            self.name = "dask-local"
        else:
            address = str(scheduler)
            try:
                self.client = Client(address, timeout=timeout)
            except (OSError, TimeoutError) as exc:
                msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise ValueError(f"Dask scheduler '{address}' is unreachable: {msg}") from None
            self.name = "dask-scheduler"
            try:
                self.client.wait_for_workers(1, timeout=timeout)
            except (OSError, TimeoutError):
                self.client.close()
                raise ValueError(f"Dask scheduler '{address}' has no worker (waited {timeout:g} s)") from None
        self.address = self.client.scheduler.address
        self.n_workers = len(self.client.scheduler_info().get("workers", {}))

    def describe(self) -> dict:
        return {"executor": self.name, "workers": self.n_workers, "scheduler": self.address}

    def map(self, fn, shared, tasks, on_result, on_failure=None):
        from distributed import as_completed
        tasks = list(tasks)
        if not tasks:
            return
        # the shared object goes to every worker once (not once per task)
        shared_f = self.client.scatter(shared, broadcast=True, hash=False)
        stamp = time.time_ns()
        futs = [self.client.submit(fn, shared_f, task, pure=False, retries=self.retries, key=f"ehsa-{stamp}-{i}")
                for i, task in enumerate(tasks)]
        index = {f.key: i for i, f in enumerate(futs)}
        try:
            for fut in as_completed(futs):
                on_result(index[fut.key], fut.result())
        finally:
            for f in futs:
                f.release()
            shared_f.release()

    def close(self):
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


def make_executor(workers: int | None = None, scheduler: str | None = None, timeout: float = 10.0) -> Executor:
    """The executor for ``--workers K`` / ``--scheduler tcp://HOST:PORT`` (neither: in this process).

    ``workers=0`` asks for a local Dask cluster sized to the machine.  Raises ``ValueError`` (one line)
    when Dask is missing or the scheduler cannot be reached.
    """
    if scheduler is not None:
        if not str(scheduler).startswith(("tcp://", "tls://", "inproc://", "ucx://")):
            raise ValueError(f"scheduler '{scheduler}' is not an address; expected tcp://HOST:PORT")
        return DaskExecutor(scheduler=scheduler, timeout=timeout)
    if workers is None or workers == 1:
        return InProcess()
    if workers < 0:
        raise ValueError(f"workers = {workers} must be ≥ 0 (0: one per core)")
    return DaskExecutor(workers=workers or None, timeout=timeout)
