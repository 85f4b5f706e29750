"""Monte Carlo throughput: units per second in one process and on a local Dask cluster, and the cost of a
Dask task (``python -m bench.montecarlo [N]``; writes bench/montecarlo.md).

Wall time and CPU time are both reported: the machine is shared, so wall time alone is disturbed by other
load.  The cluster's CPU time is the sum over its worker processes (read from each worker).
"""
from __future__ import annotations

import os
import platform
import resource
import sys
import time
from pathlib import Path


def _noop(shared, task):
    return task


def _worker_cpu(shared, task):
    return time.process_time()


def main(n: int = 32) -> str:
    from analysis.executor import DaskExecutor, InProcess
    from design.montecarlo import run_montecarlo

    rows = []
    t0, c0 = time.perf_counter(), time.process_time()
    rep = run_montecarlo(n, seed=0, executor=InProcess(), propagate=False)
    w, c = time.perf_counter() - t0, time.process_time() - c0
    rows.append(("in-process", 1, n, w, c, n / w))
    ref = rep["units"]
    for k in (2,):
        t0 = time.perf_counter()
        with DaskExecutor(workers=k) as ex:
            start = time.perf_counter() - t0
            before = ex.client.run(time.process_time)
            t1 = time.perf_counter()
            rep2 = run_montecarlo(n, seed=0, executor=ex, propagate=False)
            w2 = time.perf_counter() - t1
            after = ex.client.run(time.process_time)
            cpu_workers = sum(after[a] - before[a] for a in after)
            # per-task overhead: 200 no-op tasks through the same map
            got = []
            t2 = time.perf_counter()
            ex.map(_noop, None, list(range(200)), lambda i, r: got.append(r))
            over = (time.perf_counter() - t2) / 200
        assert rep2["units"] == ref, "cluster results differ from the in-process run"
        rows.append((f"local Dask cluster (startup {start:.1f} s)", k, n, w2, cpu_workers, n / w2))
    lines = ["# Monte Carlo throughput (`python -m bench.montecarlo`)", "",
             f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores (shared with other jobs "
             "while measured); linear figures per unit (regimes rest and sliding: two rest states, four "
             f"linearisations, margins; blocked rod at ±i_max), default tolerances, chunks of 4 units, {n} units.", "",
             "| executor | workers | units | wall [s] | CPU [s] | units/s (wall) |", "|---|---:|---:|---:|---:|---:|"]
    for name, k, nn, w, c, ups in rows:
        lines.append(f"| {name} | {k} | {nn} | {w:.2f} | {c:.2f} | {ups:.1f} |")
    lines += ["", f"Overhead per Dask task (200 no-op tasks through `DaskExecutor.map`, local cluster): "
                  f"{over * 1e3:.2f} ms wall.", "",
              "The cluster's results were checked equal to the in-process run (same seed). CPU of the cluster row is "
              "the workers' CPU; the in-process row's CPU includes building the kernel (≈1 s).",
              f"Peak RSS of the client: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB.", ""]
    text = "\n".join(lines)
    from analysis.io import atomic_write_text
    atomic_write_text(Path(__file__).with_name("montecarlo.md"), text)
    return text


if __name__ == "__main__":
    print(main(int(sys.argv[1]) if len(sys.argv) > 1 else 32))
