"""analysis.executor.LocalProcesses (issue 12, round 2): the local executor of ``ehsa sweep`` and
``ehsa envelope`` -- same results as in process, a per-task timeout, a dying worker replaced."""
import os
import time

import pytest

from analysis.executor import InProcess, LocalProcesses


def _square(shared, task):
    if task == "die":
        os._exit(3)                                   # the worker process dies mid-task
    if task == "hang":
        time.sleep(60)
    return {"pid": os.getpid(), "y": shared["k"] * task * task}


def _run(ex, tasks, on_failure=None):
    out = {}
    ex.map(_square, {"k": 3}, tasks, lambda i, r: out.__setitem__(i, r), on_failure=on_failure)
    return out


def test_results_equal_the_in_process_run_and_come_from_other_processes():
    tasks = list(range(7))
    loc = _run(LocalProcesses(2), tasks)
    ref = _run(InProcess(), tasks)
    assert sorted(loc) == tasks
    assert [loc[i]["y"] for i in tasks] == [ref[i]["y"] for i in tasks] == [3 * t * t for t in tasks]
    pids = {r["pid"] for r in loc.values()}
    assert os.getpid() not in pids and 1 <= len(pids) <= 2


def test_a_hung_task_times_out_a_dead_worker_is_replaced_and_the_rest_complete():
    tasks = [1, "hang", 2, "die", 4, 5]
    fails = []

    def on_failure(i, why, runtime):
        fails.append((i, why))
        return {"failed": why, "runtime": runtime}

    out = _run(LocalProcesses(2, timeout=1.5), tasks, on_failure)
    assert sorted(out) == list(range(6))
    assert [out[i]["y"] for i in (0, 2, 4, 5)] == [3, 12, 48, 75]
    assert "timed out after 1.5 s" in out[1]["failed"] and out[1]["runtime"] >= 1.5
    assert "died" in out[3]["failed"]
    assert sorted(i for i, _ in fails) == [1, 3]


def test_without_on_failure_a_dead_worker_raises_and_bad_settings_are_refused():
    with pytest.raises(RuntimeError, match="task 0: worker process died"):
        _run(LocalProcesses(1), ["die", 1])
    with pytest.raises(ValueError, match="processes = 0 must be a positive integer"):
        LocalProcesses(0)
    with pytest.raises(ValueError, match="timeout = -1 must be positive"):
        LocalProcesses(2, timeout=-1)
