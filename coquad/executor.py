"""Executors: where the independent tasks of a command run (docs/SCALING.md).

A command (`coquad generate`, `coquad run …`, `coquad evaluate`) cuts its work into `Task`s, one
per scene (or submission), and gives them to an executor:

- `LocalExecutor`: in this process, one after the other (or in `workers` spawned processes);
- `RayExecutor`: as Ray tasks on a Ray cluster (`RAY_ADDRESS`, else the cluster `ray start` made
  on this machine, else a local instance started here), each declaring its CPUs and memory,
  re-run by Ray when its worker process or node dies.

Both return one `Outcome` per task, in task order: the task's value, or its error when it raised.
A task that raises fails once (an error is deterministic: bad parameters stay bad) and the
others go on; what to do with failures is the command's decision. What a command writes
therefore does not depend on the executor. Ray is imported by this module only, and only when a
`RayExecutor` is used (the `coquad[ray]` extra).
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import sys
import threading
import traceback
import uuid
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coquad.errors import CoquadError

EXECUTORS = ("local", "ray")
#: Times Ray re-runs a task whose worker process or node died (Ray's own default for tasks).
DEFAULT_RETRIES = 3
GIB = 1 << 30


class ExecutorError(CoquadError):
    """An executor that cannot run the tasks: Ray missing or unreachable, a task no node can
    hold, an output folder a node does not see."""


@dataclass(frozen=True)
class Task:
    """One independent piece of a command's work.

    `fn(*args)` must be a module-level function (Ray sends it to a worker by reference) whose
    arguments pickle; paths in `args` must be absolute (a Ray worker's working folder is not the
    driver's). `num_cpus` and `memory_bytes` are declared to Ray's scheduler (memory 0:
    undeclared); `fresh_process`: run it in a process of its own (a renderer that keeps its GL
    state for the life of the process)."""

    key: str
    fn: Callable[..., Any]
    args: tuple = ()
    num_cpus: float = 1.0
    memory_bytes: int = 0
    fresh_process: bool = False


@dataclass(frozen=True)
class Outcome:
    """What one task gave: its `value`, or `error` (one line, `Type: message`) when it raised;
    `traceback` is kept for an error that is not a CoquadError (a bug, not bad input)."""

    key: str
    value: Any = None
    error: str | None = None
    traceback: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def run_task(task: Task) -> Outcome:
    """Run one task here and now, turning an exception into a failed Outcome (never a crash of
    the other tasks). KeyboardInterrupt and SIGTERM still stop everything."""
    try:
        return Outcome(task.key, task.fn(*task.args))
    except CoquadError as e:
        return Outcome(task.key, error=f"{type(e).__name__}: {e}")
    except Exception as e:  # a bug: its traceback goes with it
        return Outcome(task.key, error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc())


def failure_lines(outcomes: Iterable[Outcome]) -> list[str]:
    """One line per failed task (`key: Type: message`), in task order."""
    return [f"{o.key}: {o.error}" for o in outcomes if not o.ok]


def failure_message(outcomes: Sequence[Outcome], what: str = "scene(s)", then: str = "nothing written") -> str | None:
    """None when every task ran; else what a command says: `N of M <what> failed, <then>`, then
    each failed task's line (`key: Type: message`; a single failure is a single line)."""
    lines = [" ".join(x.strip() for x in ln.splitlines()) for ln in failure_lines(outcomes)]
    if not lines:
        return None
    head = f"{len(lines)} of {len(outcomes)} {what} failed, {then}"
    return f"{head}: {lines[0]}" if len(lines) == 1 else head + ":\n" + "\n".join(f"  {ln}" for ln in lines)


def _bar(total: int, desc: str, unit: str, progress: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not progress)


class Executor:
    """Runs tasks; `map` returns their outcomes in task order."""

    name = "executor"
    #: whether tasks run in this process (a task may then show its own progress bars)
    in_process = False

    def map(
        self,
        tasks: Sequence[Task],
        desc: str = "tasks",
        unit: str = "task",
        progress: bool = True,
        on_outcome: Callable[[Outcome], None] | None = None,
    ) -> list[Outcome]:
        """Run every task; `on_outcome(o)` is called on the driver as each finishes (in the
        order they finish), under a progress bar over finished tasks."""
        raise NotImplementedError

    def check_shared(self, paths: dict[str, str | os.PathLike], writable: str | os.PathLike | None = None) -> None:
        """Make sure every worker sees `paths` (name → path, e.g. `{"the dataset": …}`) and can
        write in the folder `writable`; an ExecutorError naming what is not seen otherwise."""

    def start(self) -> Executor:
        """Begin what takes time to set up (Ray's start), without waiting for it; returns self."""
        return self

    def close(self) -> None:
        """Release what the executor started (a local Ray instance)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LocalExecutor(Executor):
    """Tasks on this machine: in this process, one after the other (`workers` 1, today's
    behaviour), or in `workers` spawned processes, each task in a process of its own."""

    name = "local"

    def __init__(self, workers: int = 1) -> None:
        if workers < 1:
            raise ExecutorError(f"--workers must be ≥ 1, got {workers}")
        self.workers = workers

    @property
    def in_process(self) -> bool:  # type: ignore[override]
        return self.workers == 1

    def map(self, tasks, desc="tasks", unit="task", progress=True, on_outcome=None):
        tasks = list(tasks)
        out: dict[int, Outcome] = {}
        with _bar(len(tasks), desc, unit, progress) as bar:

            def done(i: int, o: Outcome) -> None:
                out[i] = o
                _report_bug(o)
                if on_outcome is not None:
                    on_outcome(o)
                bar.update(1)

            if self.workers == 1 or len(tasks) <= 1:
                for i, t in enumerate(tasks):
                    done(i, run_task(t))
            else:
                import multiprocessing as mp

                # spawn, one task per process: a renderer's GL state and a task's memory end with it
                with mp.get_context("spawn").Pool(min(self.workers, len(tasks)), maxtasksperchild=1) as pool:
                    for i, o in pool.imap_unordered(_indexed_run, list(enumerate(tasks))):
                        done(i, o)
        return [out[i] for i in range(len(tasks))]


def _indexed_run(it: tuple[int, Task]) -> tuple[int, Outcome]:
    return it[0], run_task(it[1])


def _report_bug(o: Outcome) -> None:
    if o.traceback:  # a bug in a task: its traceback, so it can be reported
        from tqdm import tqdm

        tqdm.write(f"{o.key}: unexpected error in the task:\n{o.traceback}", file=sys.stderr)


def _probe(paths: dict[str, str], probe: str | None) -> tuple[str, list[str]]:
    """On one node: which of `paths` it does not see, and whether it sees the probe file."""
    missing = [name for name, p in paths.items() if not os.path.exists(p)]
    if probe is not None and not os.path.exists(probe):
        missing.append("__probe__")
    return socket.gethostname(), missing


class RayExecutor(Executor):
    """Tasks as Ray tasks: one Ray task per `Task`, with its CPUs and memory declared, spread
    over the nodes, re-run up to `retries` times when its worker or node dies. Ray's own retry
    of exceptions is off: a task that raises fails once (`run_task` returns its error).

    Connects as `ray.init()` does (docs.ray.io, Starting Ray): `RAY_ADDRESS`, else the latest
    cluster `ray start` made on this machine, else a new local instance; in the background
    after `start`, else at the first call that needs Ray. `close` disconnects (and so stops an
    instance `ray.init` started); a Ray this process was already connected to is left as it was."""

    name = "ray"

    def __init__(self, retries: int = DEFAULT_RETRIES) -> None:
        if retries < 0:
            raise ExecutorError(f"--retries must be ≥ 0, got {retries}")
        self.retries = retries
        self._ray: Any = None
        self._connected_here = False
        self._local_instance = False
        self._start: tuple[threading.Thread, threading.Event, threading.Event] | None = None
        self._start_error: BaseException | None = None

    def start(self) -> RayExecutor:
        """Connect in a background thread and return at once, so that Ray's own start (2–4 s for
        a local instance, most of it waiting for Ray's processes; docs/SCALING.md) overlaps the
        command's preparation. The first call that needs Ray waits for it and raises what the
        connection raised; a missing extra is said here and now."""
        if self._ray is None and self._start is None:
            from coquad.clikit import require

            require("ray")
            ready, release = threading.Event(), threading.Event()

            def connect() -> None:
                try:
                    self._connect_now()
                except BaseException as e:  # noqa: BLE001 -- raised again by the thread that waits
                    self._start_error = e
                    return
                finally:
                    ready.set()
                # the processes of a local instance get Linux's parent-death signal when the
                # *thread* that started them ends: this one lives until the executor closes
                release.wait()

            thread = threading.Thread(target=connect, name="coquad: ray.init", daemon=True)
            self._start = (thread, ready, release)
            thread.start()
        return self

    def _join_start(self) -> None:
        """Wait for the connection `start` began; raise its error (once)."""
        if self._start is not None:
            self._start[1].wait()
            if self._start_error is not None:
                e, self._start_error = self._start_error, None
                raise e

    def _connect(self):
        self._join_start()
        return self._connect_now()

    def _connect_now(self):
        if self._ray is not None:
            return self._ray
        from coquad.clikit import require

        require("ray")  # one line naming the extra if it is missing
        import ray

        if not ray.is_initialized():
            import logging

            _check_reachable(ray)

            # ray.init replaces the SIGTERM handler; coquad's (clean up, exit 143) is put back.
            # Off the main thread (`start`) Ray leaves it alone, and says so: that line is dropped.
            old = signal.getsignal(signal.SIGTERM)
            quiet = _DropLine("not the main thread")
            ray_log = logging.getLogger("ray._private.worker")
            ray_log.addFilter(quiet)
            try:
                ray.init(logging_level=logging.WARNING, log_to_driver=False)
            except ConnectionError as e:
                raise ExecutorError(f"cannot reach the Ray cluster ({_first_line(e)})") from None
            finally:
                ray_log.removeFilter(quiet)
                if _in_main_thread() and old is not None:
                    signal.signal(signal.SIGTERM, old)
            self._connected_here = True
            self._local_instance = _is_local_head(ray)
        self._ray = ray
        return ray

    def nodes(self) -> list[dict]:
        """The alive nodes: `{"id", "host", "cpus", "memory_bytes"}` each."""
        ray = self._connect()
        return [
            {
                "id": n["NodeID"],
                "host": n.get("NodeManagerHostname") or n.get("NodeManagerAddress", "?"),
                "cpus": float(n.get("Resources", {}).get("CPU", 0)),
                "memory_bytes": int(n.get("Resources", {}).get("memory", 0)),
            }
            for n in ray.nodes()
            if n.get("Alive")
        ]

    def check_shared(self, paths, writable=None):
        ray = self._connect()  # first: while `start`'s thread imports Ray, this one must not
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        paths = {name: str(Path(p).resolve()) for name, p in paths.items() if p is not None}
        probe = None
        if writable is not None:
            probe = Path(writable).resolve() / f".coquad-probe-{uuid.uuid4().hex}"
            probe.write_text("written by the driver: every node must see this file\n")
        try:
            nodes = self.nodes()
            arg = None if probe is None else str(probe)
            if self._local_instance and [n["host"] for n in nodes] == [socket.gethostname()]:
                # an instance started here has one node, this machine, which sees what the
                # driver sees: the probe runs here (on a node, a worker's start would be on the
                # command's critical path)
                answers = [_probe(paths, arg)]
            else:
                remote = ray.remote(_probe)
                refs = [
                    remote.options(
                        num_cpus=0,
                        scheduling_strategy=NodeAffinitySchedulingStrategy(n["id"], soft=False),
                        name="coquad:probe",
                    ).remote(paths, arg)
                    for n in nodes
                ]
                answers = ray.get(refs)
            for host, missing in answers:
                if missing:
                    seen_not = f"the folder {writable} (written here, not seen there)"
                    what = [seen_not if m == "__probe__" else f"{m} {paths[m]}" for m in missing]
                    raise ExecutorError(
                        f"Ray node {host} does not see {', '.join(what)}: coquad on Ray needs one file system "
                        "shared by every node at the same path (docs/SCALING.md)"
                    )
        finally:
            if probe is not None:
                probe.unlink(missing_ok=True)

    def _fit(self, tasks: Sequence[Task]) -> list[Task]:
        """Tasks asking for more CPUs than the largest node has are given that node's CPUs
        (they run slower, not never); memory no node has is an error, before any task runs
        (Ray would otherwise wait for such a node forever)."""
        nodes = self.nodes()
        max_cpus = max((n["cpus"] for n in nodes), default=0.0)
        max_mem = max((n["memory_bytes"] for n in nodes), default=0)
        if max_cpus <= 0:
            raise ExecutorError("the Ray cluster has no node with a CPU")
        out = []
        for t in tasks:
            if t.memory_bytes > max_mem:
                raise ExecutorError(
                    f"{t.key}: the task declares {t.memory_bytes / GIB:.1f} GiB of memory, and the largest "
                    f"Ray node has {max_mem / GIB:.1f} GiB (lower --task-memory, or add a larger node)"
                )
            out.append(t if t.num_cpus <= max_cpus else Task(**{**t.__dict__, "num_cpus": max_cpus}))
        return out

    def map(self, tasks, desc="tasks", unit="task", progress=True, on_outcome=None):
        ray = self._connect()
        tasks = self._fit(list(tasks))
        remote = ray.remote(run_task)
        # `max_calls` is not a per-call option: a remote function of its own for fresh processes
        remote_fresh = ray.remote(max_calls=1)(run_task) if any(t.fresh_process for t in tasks) else None
        refs = {}
        for i, t in enumerate(tasks):
            opts = dict(
                num_cpus=t.num_cpus,
                max_retries=self.retries,
                retry_exceptions=False,
                scheduling_strategy="SPREAD",
                name=f"coquad:{t.key}",
            )
            if t.memory_bytes:
                opts["memory"] = int(t.memory_bytes)
            refs[(remote_fresh if t.fresh_process else remote).options(**opts).remote(t)] = i
        out: dict[int, Outcome] = {}
        pending = list(refs)
        try:
            with _bar(len(tasks), desc, unit, progress) as bar:
                while pending:
                    done, pending = ray.wait(pending, num_returns=1)
                    i = refs[done[0]]
                    try:
                        o = ray.get(done[0])
                    except ray.exceptions.RayError as e:  # its worker or node died more than `retries` times
                        o = Outcome(tasks[i].key, error=f"{type(e).__name__}: {_first_line(e)}")
                    out[i] = o
                    _report_bug(o)
                    if on_outcome is not None:
                        on_outcome(o)
                    bar.update(1)
        except BaseException:
            for r in pending:  # Ctrl-C / SIGTERM: no task goes on writing after the driver left
                ray.cancel(r, force=True)
            raise
        return [out[i] for i in range(len(tasks))]

    def close(self) -> None:
        try:
            self._join_start()  # a connection still under way is waited for, then closed
        except BaseException:  # noqa: BLE001 -- it never connected: nothing to close
            self._start_error = None
        if self._ray is not None and self._connected_here:
            _stop_monitor(self._ray)
            self._ray.shutdown()
        if self._start is not None:
            thread, _, release = self._start
            release.set()
            thread.join()
            self._start = None
        self._ray, self._connected_here, self._local_instance = None, False, False


class _DropLine:
    """A logging filter dropping the records whose message contains `text`."""

    def __init__(self, text: str) -> None:
        self.text = text

    def filter(self, record) -> bool:
        return self.text not in record.getMessage()


def _is_local_head(ray) -> bool:
    """Whether `ray.init()` started a new instance here (its head node is this process's)
    rather than joining a cluster. Ray's node object is private API: anything unexpected says
    no, which only costs the shared-folder probe."""
    try:
        from ray._private import worker as ray_worker

        node = ray_worker._global_node
        return node is not None and node.is_head()
    except Exception:  # noqa: BLE001
        return False


def _stop_monitor(ray) -> None:
    """Kill the autoscaler monitor of a local instance this process started, before
    `ray.shutdown()`: the monitor does not exit on SIGTERM, so shutdown waits out its 1-s grace
    (measured: 1.0 of 1.4 s; docs/SCALING.md). A local instance has nothing to autoscale. Ray's
    node object is private API: anything unexpected leaves shutdown to do it all."""
    if not _is_local_head(ray):
        return  # connected to a cluster someone else started: its processes are not ours
    try:
        from ray._private import ray_constants
        from ray._private import worker as ray_worker

        node = ray_worker._global_node
        for info in node.all_processes.get(ray_constants.PROCESS_TYPE_MONITOR, []):
            if info.process.poll() is None:
                info.process.kill()
                info.process.wait(timeout=1.0)
    except Exception:  # noqa: BLE001 -- an optimisation only; ray.shutdown() still stops it
        return


#: seconds a Ray head's port gets to answer before the cluster counts as unreachable
REACH_TIMEOUT_S = 3.0


def _cluster_address(ray) -> tuple[str, str] | None:
    """(what names it, address) of the cluster `ray.init()` will join, or None when it will
    start a local instance: `RAY_ADDRESS`, else the record `ray start` leaves on this machine
    (`$RAY_TMPDIR/ray/ray_current_cluster`, by default under /tmp)."""
    if os.environ.get("RAY_ADDRESS"):
        return "RAY_ADDRESS", os.environ["RAY_ADDRESS"]
    try:  # Ray's own reader of that record; a Ray without it just skips this check
        from ray._common.utils import get_ray_address_file

        record = Path(get_ray_address_file(None))
        address = record.read_text().strip() if record.is_file() else ""
    except Exception:
        return None
    return (f"the record of the last `ray start` here ({record})", address) if address else None


def _check_reachable(ray) -> None:
    """One line instead of Ray's minutes of retries when the cluster it would join does not
    answer (a mistyped RAY_ADDRESS; a head that died without `ray stop`, whose record stays)."""
    found = _cluster_address(ray)
    if found is None:
        return
    source, address = found
    host_port = address.removeprefix("ray://")
    host, _, port = host_port.rpartition(":")
    if not host or not port.isdigit():  # "auto", "local", a URL: Ray's to interpret
        return
    try:
        socket.create_connection((host, int(port)), timeout=REACH_TIMEOUT_S).close()
    except OSError as e:
        fix = "set RAY_ADDRESS to a running head" if source == "RAY_ADDRESS" else "`ray stop` clears the record"
        raise ExecutorError(
            f"no Ray cluster answers at {address} (from {source}): {e.strerror or type(e).__name__}; {fix}"
        ) from None


def _first_line(e: BaseException) -> str:
    lines = [x for x in str(e).splitlines() if x.strip()]
    return lines[0] if lines else type(e).__name__


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def make_executor(name: str = "local", workers: int | None = None, retries: int = DEFAULT_RETRIES) -> Executor:
    """The executor called `name`: `local` (with `workers` processes) or `ray`."""
    if name == "local":
        return LocalExecutor(1 if workers is None else workers)
    if name == "ray":
        if workers not in (None, 1):
            raise ExecutorError("--workers is for --executor local; on Ray the cluster's CPUs decide")
        return RayExecutor(retries)
    raise ExecutorError(f"--executor must be one of {', '.join(EXECUTORS)}, got {name!r}")


# --------------------------------------------------------------------------- command line


def add_executor_arguments(p: argparse.ArgumentParser, cpus: float, memory: str, per: str = "scene") -> None:
    """`--executor`, `--retries`, `--task-cpus`, `--task-memory` (one group, docs/SCALING.md);
    `cpus` / `memory`: the command's measured defaults per task (memory as said in --help);
    `per`: what one task is (a scene, a submission)."""
    g = p.add_argument_group("where the tasks run (docs/SCALING.md)")
    g.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="local",
        help=f"local: on this machine (default); ray: one Ray task per {per} on a Ray cluster (RAY_ADDRESS, "
        'else the one `ray start` made here, else a local instance; pip install "coquad[ray]")',
    )
    g.add_argument(
        "--retries",
        type=int,
        default=DEFAULT_RETRIES,
        help=f"ray: times a task is re-run when its worker or node dies (default: {DEFAULT_RETRIES}); "
        "a task that raises an error fails once",
    )
    g.add_argument("--task-cpus", type=float, metavar="N", help=f"ray: CPUs declared per task (default: {cpus:g})")
    g.add_argument(
        "--task-memory", type=float, metavar="GIB", help=f"ray: memory declared per task (default: {memory})"
    )


def executor_from_args(args: argparse.Namespace, workers: int | None = None) -> Executor:
    """The command's executor, already starting (`Executor.start`): made before the command's
    own preparation, Ray's start overlaps it."""
    return make_executor(args.executor, workers, args.retries).start()


def task_resources(args: argparse.Namespace, cpus: float, memory_bytes: int | None) -> tuple[float, int | None]:
    """The CPUs and memory each task declares: the command's defaults (memory None: the command
    computes it per task), or `--task-cpus` / `--task-memory` where given."""
    c = cpus if getattr(args, "task_cpus", None) is None else args.task_cpus
    m = memory_bytes if getattr(args, "task_memory", None) is None else int(args.task_memory * GIB)
    if c <= 0:
        raise ExecutorError(f"--task-cpus must be > 0, got {c:g}")
    if m is not None and m < 0:
        raise ExecutorError(f"--task-memory must be ≥ 0, got {m / GIB:g}")
    return float(c), m
