"""The executor layer (coquad.executor): outcomes in task order, a failing task isolated and run
once, a bug's traceback kept, a killed worker's task re-run by Ray, refusals before any task."""

import os
import shutil
import signal
import sys
import time
from pathlib import Path

import pytest

from coquad.clikit import MissingExtraError, is_available
from coquad.errors import CoquadError
from coquad.executor import (
    ExecutorError,
    LocalExecutor,
    Outcome,
    RayExecutor,
    Task,
    failure_lines,
    make_executor,
    run_task,
)


class BadInput(CoquadError):
    pass


def square_or_fail(x: int, log: str | None = None) -> int:
    """x², a CoquadError for x = 3, a bug (ZeroDivisionError) for x = 4; each call logged."""
    if log:
        with open(log, "a") as f:
            f.write(f"{x} {os.getpid()}\n")
    if x == 3:
        raise BadInput("three is bad input")
    if x == 4:
        return 1 // 0
    return x * x


def die_once(marker: str) -> str:
    """Kills its own process the first time (a worker lost mid-task), returns the second time."""
    if not os.path.exists(marker):
        Path(marker).write_text(str(os.getpid()))
        os.kill(os.getpid(), signal.SIGKILL)
    return "second attempt"


def always_die() -> None:
    os.kill(os.getpid(), signal.SIGKILL)


def tasks(log=None):
    return [Task(f"t{i}", square_or_fail, (i, log)) for i in range(6)]


def check_outcomes(outs: list[Outcome]) -> None:
    assert [o.key for o in outs] == [f"t{i}" for i in range(6)]
    assert [o.value for o in outs if o.ok] == [0, 1, 4, 25]
    assert outs[3].error == "BadInput: three is bad input" and outs[3].traceback is None
    assert outs[4].error.startswith("ZeroDivisionError") and "1 // 0" in outs[4].traceback
    assert failure_lines(outs) == ["t3: BadInput: three is bad input", f"t4: {outs[4].error}"]


def test_run_task_turns_errors_into_outcomes_but_not_interrupts():
    assert run_task(Task("a", square_or_fail, (2,))) == Outcome("a", 4)
    assert not run_task(Task("b", square_or_fail, (3,))).ok

    def interrupted():
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_task(Task("c", interrupted))


@pytest.mark.parametrize("workers", [1, 2])
def test_local_executor_keeps_order_and_isolates_failures(workers, tmp_path, capsys):
    log = tmp_path / "calls.txt"
    seen = []
    outs = LocalExecutor(workers).map(tasks(str(log)), progress=False, on_outcome=lambda o: seen.append(o.key))
    check_outcomes(outs)
    assert sorted(seen) == [o.key for o in outs]
    calls = log.read_text().split("\n")[:-1]
    assert sorted(int(c.split()[0]) for c in calls) == list(range(6))  # each task ran once
    pids = {c.split()[1] for c in calls}
    assert (pids == {str(os.getpid())}) if workers == 1 else (str(os.getpid()) not in pids)
    assert "unexpected error in the task" in capsys.readouterr().err  # the bug's traceback is shown


def test_make_executor_refusals():
    with pytest.raises(ExecutorError, match="--executor must be one of local, ray"):
        make_executor("slurm")
    with pytest.raises(ExecutorError, match="--workers is for --executor local"):
        make_executor("ray", workers=4)
    with pytest.raises(ExecutorError, match="--workers must be ≥ 1"):
        make_executor("local", workers=0)
    with pytest.raises(ExecutorError, match="--retries must be ≥ 0"):
        RayExecutor(-1)


@pytest.mark.skipif(is_available("ray"), reason="Ray is installed here")
def test_ray_missing_is_one_line_naming_the_extra():
    with pytest.raises(MissingExtraError, match=r"coquad\[ray\]"):
        RayExecutor().nodes()


@pytest.fixture
def ray_ex(on_ray):
    # the test functions travel by value: Ray's workers cannot import this test module
    import ray.cloudpickle

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    with RayExecutor(retries=2) as ex:
        yield ex
    ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


def test_ray_executor_outcomes_match_local_and_a_failure_runs_once(ray_ex, tmp_path):
    assert len(ray_ex.nodes()) == 2
    log = tmp_path / "calls.txt"
    outs = ray_ex.map(tasks(str(log)), progress=False)
    check_outcomes(outs)
    calls = log.read_text().split("\n")[:-1]
    # every task once (Ray's retries are for dead workers, not for errors), on both nodes' workers
    assert sorted(int(c.split()[0]) for c in calls) == list(range(6))


def test_ray_reruns_the_task_of_a_killed_worker(ray_ex, tmp_path):
    marker = tmp_path / "first_attempt_pid"
    (o,) = ray_ex.map([Task("k", die_once, (str(marker),))], progress=False)
    assert o == Outcome("k", "second attempt")
    assert marker.is_file()  # the first attempt ran and its process died


def test_ray_gives_up_after_the_retries_with_one_line(ray_ex):
    t0 = time.time()
    (o,) = ray_ex.map([Task("dies", always_die)], progress=False)
    assert not o.ok and "\n" not in o.error and time.time() - t0 < 120
    assert o.error.split(":")[0].endswith("Error")


def test_ray_refuses_what_no_node_can_run_before_any_task(ray_ex, tmp_path):
    with pytest.raises(ExecutorError, match="declares 4096.0 GiB of memory"):
        ray_ex.map([Task("big", square_or_fail, (1,), memory_bytes=4096 << 30)], progress=False)
    # more CPUs than a node has: given the largest node's, so it runs (slower) instead of waiting forever
    (o,) = ray_ex.map([Task("wide", square_or_fail, (5,), num_cpus=8)], progress=False)
    assert o.value == 25
    with pytest.raises(ExecutorError, match="does not see the dataset .*/nowhere.*shared by every node"):
        ray_ex.check_shared({"the dataset": tmp_path / "nowhere"}, writable=tmp_path)
    ray_ex.check_shared({"the dataset": tmp_path}, writable=tmp_path)  # seen by both nodes
    assert not list(tmp_path.glob(".coquad-probe-*"))  # the probe file is removed


def _closed_port() -> int:
    import socket

    with socket.socket() as s:  # a port nothing listens on once this socket is closed
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.skipif(not is_available("ray"), reason="needs Ray (coquad[ray])")
@pytest.mark.parametrize("background", [False, True], ids=["connect", "start"])
@pytest.mark.parametrize("source", ["RAY_ADDRESS", "record"])
def test_a_cluster_that_does_not_answer_is_one_line_not_minutes_of_retries(source, background, tmp_path, monkeypatch):
    import ray

    address = f"127.0.0.1:{_closed_port()}"
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    if source == "RAY_ADDRESS":
        monkeypatch.setenv("RAY_ADDRESS", address)
        names = ["RAY_ADDRESS", address]
    else:  # a head that died without `ray stop` leaves its record behind
        monkeypatch.setenv("RAY_TMPDIR", str(tmp_path))
        (tmp_path / "ray").mkdir()
        (tmp_path / "ray" / "ray_current_cluster").write_text(address + "\n")
        names = [address, "ray_current_cluster", "ray stop"]
    assert not ray.is_initialized()
    t0 = time.time()
    ex = RayExecutor()
    if background:  # the connection's error, met in `start`'s thread, is raised where Ray is first needed
        assert ex.start() is ex
    with pytest.raises(ExecutorError) as e:
        ex.nodes()
    assert time.time() - t0 < 10 and not ray.is_initialized()
    assert "\n" not in str(e.value) and all(n in str(e.value) for n in names)
    ex.close()  # nothing to close: no error


@pytest.mark.skipif(not is_available("ray"), reason="needs Ray (coquad[ray])")
def test_an_instance_started_here_is_stopped_whole_and_its_monitor_killed_first(monkeypatch):
    import tempfile

    import ray
    from ray._private import ray_constants
    from ray._private import worker as ray_worker

    from coquad.executor import _stop_monitor

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    # no record of another cluster to join; short, as Ray's socket paths must be < 108 bytes
    ray_tmp = tempfile.mkdtemp(prefix="coquad-ray-")
    monkeypatch.setenv("RAY_TMPDIR", ray_tmp)
    assert not ray.is_initialized()
    ex = RayExecutor()
    assert len(ex.nodes()) == 1
    procs = [i.process for infos in ray_worker._global_node.all_processes.values() for i in infos]
    (monitor,) = [i.process for i in ray_worker._global_node.all_processes[ray_constants.PROCESS_TYPE_MONITOR]]
    assert all(p.poll() is None for p in procs)
    _stop_monitor(ray)
    assert monitor.poll() is not None  # killed, not left to shutdown's 1-s grace
    assert all(p.poll() is None for p in procs if p is not monitor)  # the rest untouched
    ex.close()
    assert not ray.is_initialized()
    assert all(p.poll() is not None for p in procs)  # nothing of the instance left running
    shutil.rmtree(ray_tmp, ignore_errors=True)


@pytest.mark.skipif(not is_available("ray"), reason="needs Ray (coquad[ray])")
def test_an_instance_started_in_the_background_lives_until_close(monkeypatch, tmp_path, capfd):
    """`start` returns at once; the instance its thread started outlives that thread's ray.init
    (Linux kills a thread's children when the thread ends: they must not die before close);
    coquad's SIGTERM handler stays; the shared-folder check runs on this machine."""
    import math
    import socket
    import tempfile

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    ray_tmp = tempfile.mkdtemp(prefix="coquad-ray-")
    monkeypatch.setenv("RAY_TMPDIR", ray_tmp)

    def handler(signum, frame):
        pass

    old = signal.signal(signal.SIGTERM, handler)
    try:
        t0 = time.time()
        ex = RayExecutor().start()
        assert time.time() - t0 < 1.0  # Ray's start (seconds) is not waited for
        (node,) = ex.nodes()  # waits for it
        assert node["host"] == socket.gethostname()
        from ray._private import worker as ray_worker

        procs = [i.process for infos in ray_worker._global_node.all_processes.values() for i in infos]
        time.sleep(1.0)  # the connecting thread's work is long done
        assert all(p.poll() is None for p in procs)
        (o,) = ex.map([Task("t", math.factorial, (5,))], progress=False)
        assert o == Outcome("t", 120)
        assert signal.getsignal(signal.SIGTERM) is handler
        with pytest.raises(ExecutorError, match=f"Ray node {node['host']} does not see the dataset .*nowhere"):
            ex.check_shared({"the dataset": tmp_path / "nowhere"}, writable=tmp_path)
        ex.check_shared({"the dataset": tmp_path}, writable=tmp_path)
        assert not list(tmp_path.glob(".coquad-probe-*"))
        thread = ex._start[0]
        ex.close()
        assert not thread.is_alive()
        assert all(p.poll() is not None for p in procs)  # nothing of the instance left running
        assert "not the main thread" not in capfd.readouterr().err
    finally:
        signal.signal(signal.SIGTERM, old)
        shutil.rmtree(ray_tmp, ignore_errors=True)
