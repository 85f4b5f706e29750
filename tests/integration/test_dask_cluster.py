"""A campaign through a real Dask cluster: a `dask scheduler` and two `dask worker` processes on 127.0.0.1
(issue 12, item 6).  The fixture starts them on free ports and stops them at teardown."""
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")

from analysis.executor import DaskExecutor, make_executor  # noqa: E402
from analysis.tolerances import load_tolerances  # noqa: E402
from design.montecarlo import run_montecarlo  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TOL = """
[parameters.x_null]
distribution = "normal"
sigma = 1e-6
per_pipe = true
source = "test"
[parameters.R_coil]
distribution = "normal"
sigma_rel = 0.03
per_pipe = true
source = "test"
[parameters.d_jet]
distribution = "normal"
sigma = 2e-6
per_pipe = true
source = "test"
"""


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("OMP_NUM_THREADS", "1")
    env["MPLBACKEND"] = "Agg"
    return env


class Cluster:
    def __init__(self, n_workers=2):
        self.port = _free_port()
        self.address = f"tcp://127.0.0.1:{self.port}"
        self.procs = []
        self.scheduler = self._start([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                      "--port", str(self.port), "--no-dashboard"])
        self.workers = [self._start([sys.executable, "-m", "distributed.cli.dask_worker", self.address,
                                     "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
                                     "--name", f"w{k}"]) for k in range(n_workers)]
        from distributed import Client
        deadline = time.time() + 60
        while True:
            try:
                with Client(self.address, timeout=5) as c:
                    c.wait_for_workers(n_workers, timeout=60)
                break
            except (OSError, TimeoutError):
                if time.time() > deadline:
                    self.stop()
                    raise
                time.sleep(0.5)

    def _start(self, cmd):
        p = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
        self.procs.append(p)
        return p

    def stop(self):
        for p in self.procs[::-1]:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


@pytest.fixture(scope="module")
def tol(tmp_path_factory):
    p = tmp_path_factory.mktemp("tol") / "tol.toml"
    p.write_text(TOL)
    return load_tolerances(p)


@pytest.fixture(scope="module")
def local(tol):
    return run_montecarlo(12, tol, seed=21, chunk_size=2, propagate=False)


@pytest.fixture
def cluster():
    c = Cluster(2)
    yield c
    c.stop()


def _units(rep):
    return rep["units"]


def test_a_campaign_on_a_real_cluster_equals_the_local_run_and_survives_a_dead_worker(cluster, tol, local, tmp_path):
    # 1. the same seed gives the same numbers on the cluster as in this process
    with make_executor(scheduler=cluster.address) as ex:
        assert ex.n_workers == 2
        rep = run_montecarlo(12, tol, seed=21, chunk_size=2, executor=ex, out=tmp_path / "a", propagate=False)
    assert rep["executor"]["executor"] == "dask-scheduler"
    assert _units(rep) == _units(local)
    assert rep["yield"] == local["yield"] and rep["percentiles"] == local["percentiles"]

    # 2. one worker killed (SIGKILL) while the campaign runs: every unit still comes back, unchanged
    victim = cluster.workers[1]
    killed = []

    class KillsAWorker(DaskExecutor):
        def map(self, fn, shared, tasks, on_result):
            def first(i, res):
                if not killed:
                    os.kill(victim.pid, signal.SIGKILL)
                    killed.append(i)
                on_result(i, res)
            super().map(fn, shared, tasks, first)

    ex = KillsAWorker(scheduler=cluster.address)
    try:
        rep2 = run_montecarlo(12, tol, seed=21, chunk_size=2, executor=ex, out=tmp_path / "b", propagate=False)
    finally:
        ex.close()
    assert killed and victim.wait(timeout=10) == -signal.SIGKILL
    assert len(rep2["units"]) == 12 and all(u["converged"] for u in rep2["units"])
    assert _units(rep2) == _units(local)
    assert len(list((tmp_path / "b" / "chunks").glob("chunk_*.json"))) == 6


def test_an_unreachable_scheduler_is_one_clear_value_error():
    port = _free_port()                       # nothing listens there
    with pytest.raises(ValueError, match=rf"Dask scheduler 'tcp://127.0.0.1:{port}' is unreachable") as exc:
        make_executor(scheduler=f"tcp://127.0.0.1:{port}", timeout=2.0)
    assert len(str(exc.value).splitlines()) == 1


@pytest.mark.slow
def test_envelope_and_sweep_run_on_the_cluster_with_the_local_results(cluster):
    from analysis.envelope import quick_cases, run_envelope
    from analysis.frequency import run_campaign, thesis_cases
    cases = quick_cases()[:2]
    loc = run_envelope(cases, processes=1, progress=False)
    with make_executor(scheduler=cluster.address) as ex:
        rem = run_envelope(cases, progress=False, executor=ex)
        fc = thesis_cases((5.0,), (20.0,), (17.0,))[:1]
        sw = run_campaign(fc, [10.0, 50.0], workers=1, cache_dir=None, progress=False, executor=ex)
    for a, b in zip(loc["cases"], rem["cases"]):
        assert a["label"] == b["label"] and a["passed"] == b["passed"] and a["worst"] == b["worst"]
    sl = run_campaign(fc, [10.0, 50.0], workers=1, cache_dir=None, progress=False)
    assert [p.get("ok") for p in sw[0]["points"]] == [True, True]
    def strip(pts):
        return [{k: v for k, v in p.items() if k != "wall_s"} for p in pts]
    assert strip(sw[0]["points"]) == strip(sl[0]["points"])
