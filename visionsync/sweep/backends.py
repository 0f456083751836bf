"""Where the cases run: in this process, on a local spawn pool, or on a Ray cluster.

Every backend runs the same task (:func:`visionsync.sweep.task.run_case`) on each job and calls
``on_row`` in this process, once per job, as results come in (in completion order). A case's own
failure is a row, never an exception; a worker that dies is a ``failed`` row for the case it ran,
and the sweep goes on.

* :class:`SerialBackend` — in this process (for the API and tests; a crash ends the sweep).
* :class:`LocalBackend` — :func:`visionsync.signals.worker_pool`: spawned workers that ignore
  SIGINT and die with this process. Short cases travel in batches (one task runs several, so a
  0.2 s case does not pay the pool's per-task overhead on its own). A dead worker breaks the whole pool
  (``BrokenProcessPool``): the jobs that were in flight are then re-run one at a time, each in a
  fresh single-worker pool, so the one that kills its worker is found and marked, and a new pool
  takes the remaining jobs.
* :class:`RayBackend` — the same task as a Ray remote function (no retries), on the cluster at
  ``address`` or on a local Ray instance started for the run (``num_cpus`` = workers). Ray is an
  optional extra (``pip install 'visionsync[cluster]'``).
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import subprocess
import sys
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from visionsync.errors import ConfigError, VisionSyncError
from visionsync.signals import deferred, keep_signal_handlers, worker_pool
from visionsync.sweep.task import CaseJob, Task, failed_row, quiet_worker, run_batch, run_case

__all__ = [
    "Backend",
    "SerialBackend",
    "LocalBackend",
    "RayBackend",
    "BackendError",
    "make_backend",
    "BACKENDS",
    "RAY_INSTALL",
]

log = logging.getLogger(__name__)

#: The backends ``visionsync sweep --backend`` offers.
BACKENDS = ("local", "ray")
#: How to install the Ray backend.
RAY_INSTALL = "pip install 'visionsync[cluster]' (or pip install 'ray[default]')"

OnRow = Callable[[dict[str, Any]], None]


class BackendError(VisionSyncError, RuntimeError):
    """A backend cannot start: Ray missing, a cluster that cannot be reached."""


class Backend(ABC):
    """Runs jobs and hands back their rows.

    Attributes:
        name: the backend's name (in the sweep's log and summary).
        workers: how many cases run at once.
    """

    name = "backend"

    def __init__(self, workers: int = 1, task: Task = run_case) -> None:
        if workers < 1:
            raise ConfigError(f"workers must be >= 1, got {workers}")
        self.workers = workers
        self.task = task

    def start(self, env: Mapping[str, str]) -> None:  # noqa: B027 - optional hook
        """Connect or check before any job (called once, before :meth:`run`)."""

    @abstractmethod
    def run(self, jobs: Sequence[CaseJob], on_row: OnRow) -> None:
        """Run every job; ``on_row(row)`` for each as it finishes."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release what :meth:`start` took."""


class SerialBackend(Backend):
    """Every job in this process, one after the other."""

    name = "serial"

    def run(self, jobs: Sequence[CaseJob], on_row: OnRow) -> None:
        for job in jobs:
            on_row(self.task(job))


def _died(job: CaseJob, exc: object, exitcode: int | None = None) -> dict[str, Any]:
    code = f" (exit status {exitcode})" if exitcode is not None else ""
    return failed_row(job.key, f"the worker process died while running this case{code}: {exc}")


class LocalBackend(Backend):
    """A spawn process pool on this machine (:func:`visionsync.signals.worker_pool`).

    Cases are submitted in batches of about ``batch_s`` seconds of work, by the mean wall time of
    the cases done so far (one case a task until the first returns), never so large that fewer
    than ``workers * window`` batches are left to share: the pool's per-task cost (pickling, the
    queues, a result's round trip) is paid once per batch, and the last batches still balance.

    Args:
        workers: processes.
        task: the task (a module-level function).
        window: tasks in flight per worker (submitted ahead, so no worker waits for the next).
        batch_s: seconds of work a batch aims at (0: one case a task).
    """

    name = "local"

    def __init__(
        self, workers: int = 2, task: Task = run_case, window: int = 2, batch_s: float = 1.0
    ) -> None:
        super().__init__(workers, task)
        self.window = max(1, window)
        self.batch_s = batch_s
        self._done = 0
        self._wall = 0.0
        #: Cases per task submitted, in order (what the batching chose; the benchmark reports it).
        self.batches: list[int] = []

    def _batch_size(self, queued: int) -> int:
        if self.batch_s <= 0 or not self._done:
            return 1
        per_case = self._wall / self._done
        share = queued // (self.workers * self.window)
        return max(1, share if per_case <= 0 else min(int(self.batch_s / per_case), share))

    def start(self, env: Mapping[str, str]) -> None:
        os.environ.update(env)  # spawned workers inherit it before their first import

    def run(self, jobs: Sequence[CaseJob], on_row: OnRow) -> None:
        queue: deque[CaseJob] = deque(jobs)
        suspects: deque[CaseJob] = deque()
        while queue or suspects:
            if suspects:
                on_row(self._isolated(suspects.popleft()))
                continue
            inflight: dict[Future[list[dict[str, Any]]], list[CaseJob]] = {}
            try:
                with worker_pool(self.workers, quiet_worker) as pool:
                    self._drain(pool, queue, inflight, on_row)
            except BrokenProcessPool as exc:
                log.warning(
                    "sweep: a worker process died (%s); re-running the %d case(s) it may have "
                    "held one at a time",
                    exc,
                    len(inflight),
                )
                for f, batch in inflight.items():
                    if f.done() and not f.cancelled() and f.exception() is None:
                        for row in f.result():
                            on_row(row)
                    else:
                        suspects.extend(batch)

    def _drain(
        self, pool: Any, queue: deque[CaseJob], inflight: dict[Future[list[dict[str, Any]]], list[CaseJob]],
        on_row: OnRow,
    ) -> None:
        limit = self.workers * self.window
        while queue or inflight:
            while queue and len(inflight) < limit:
                batch = [queue[i] for i in range(self._batch_size(len(queue)))]
                # a broken pool raises here: the batch stays queued
                inflight[pool.submit(run_batch, self.task, batch)] = batch
                for _ in batch:
                    queue.popleft()
                self.batches.append(len(batch))
            done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
            for f in done:
                rows = f.result()  # BrokenProcessPool propagates: run() sorts the in-flight jobs
                del inflight[f]
                for row in rows:
                    self._done += 1
                    self._wall += float(row.get("wall_s", 0.0))
                    on_row(row)

    def _isolated(self, job: CaseJob) -> dict[str, Any]:
        """Run one job alone in a fresh single-worker pool; a dead worker is that job's fault."""
        processes: list[Any] = []
        try:
            with worker_pool(1, quiet_worker) as pool:
                f = pool.submit(self.task, job)
                processes = list(getattr(pool, "_processes", {}).values())
                return f.result()
        except BrokenProcessPool as exc:
            codes = [p.exitcode for p in processes if getattr(p, "exitcode", None) is not None]
            row = _died(job, exc, codes[0] if codes else None)
            log.warning("sweep: case %s: %s", job.key, row["message"])
            return row


class RayBackend(Backend):
    """The task on a Ray cluster (``address``), or on a local Ray instance started for the run.

    Args:
        workers: CPUs of the local instance (ignored with ``address``: the cluster decides).
        address: ``host:port`` of a running cluster's head (``ray://host:port`` for Ray Client), or
            None for a local instance.
        task: the task.
    """

    name = "ray"

    def __init__(self, workers: int = 2, address: str | None = None, task: Task = run_case) -> None:
        super().__init__(workers, task)
        self.address = address
        self._ray: Any = None
        self._started: list[int] = []
        self._guard: subprocess.Popen[bytes] | None = None

    def start(self, env: Mapping[str, str]) -> None:
        try:
            import ray
        except ImportError:
            raise BackendError(
                f"--backend ray needs Ray, which is not installed: {RAY_INSTALL}; or run on "
                "this machine with --backend local"
            ) from None
        if self.address:
            _check_reachable(self.address)
        runtime_env = {"env_vars": dict(env)} if env else None
        kwargs: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "logging_level": logging.WARNING,
            "runtime_env": runtime_env,
            "configure_logging": True,
        }
        before = set(_descendants([os.getpid()]))
        try:
            with keep_signal_handlers():  # Ray's own would abort the command (a stack dump, 134)
                if self.address:
                    ray.init(address=self.address, **kwargs)
                else:
                    ray.init(num_cpus=self.workers, **kwargs)
        except Exception as exc:  # noqa: BLE001 - Ray raises ConnectionError, RuntimeError, ValueError, ...
            where = f"the Ray cluster at {self.address!r}" if self.address else "a local Ray instance"
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise BackendError(
                f"cannot reach {where}: {first}; check the address (the head's host:port), "
                "or run on this machine with --backend local"
            ) from None
        self._ray = ray
        # The processes of a local instance this call started (GCS, raylet, agents): ended at close,
        # and by a guard process if this one is killed (SIGKILL: no handler runs here).
        self._started = [] if self.address else [p for p in _descendants([os.getpid()]) if p not in before]
        self._guard = _start_guard(self._started) if self._started else None
        log.info("sweep: Ray %s, %s CPUs", ray.__version__, ray.cluster_resources().get("CPU", "?"))

    def run(self, jobs: Sequence[CaseJob], on_row: OnRow) -> None:
        ray = self._ray
        if ray is None:
            raise RuntimeError("RayBackend.start() was not called")
        remote = ray.remote(num_cpus=1, max_retries=0)(self.task)
        queue: deque[CaseJob] = deque(jobs)
        limit = 2 * max(self.workers, int(ray.cluster_resources().get("CPU", self.workers)))
        inflight: dict[Any, CaseJob] = {}
        try:
            while queue or inflight:
                while queue and len(inflight) < limit:
                    job = queue.popleft()
                    inflight[remote.remote(job)] = job
                done, _ = ray.wait(list(inflight), num_returns=1)
                for ref in done:
                    job = inflight.pop(ref)
                    try:
                        row = ray.get(ref)
                    except ray.exceptions.RayError as exc:  # the worker died, or the task raised
                        text = str(exc).strip().splitlines()
                        row = _died(job, type(exc).__name__ + (f": {text[0]}" if text else ""))
                    on_row(row)
        except BaseException:
            for ref in inflight:
                ray.cancel(ref, force=True)
            raise

    def close(self) -> None:
        """Disconnect; a local instance started by :meth:`start` is shut down, its agents with it
        (:func:`_end_local_instance`)."""
        if self._ray is not None:
            ray, self._ray = self._ray, None
            with deferred():  # a second signal does not split the shutdown
                pids = self._started + _descendants(self._started)
                ray.shutdown()
                _end_local_instance(pids)
                self._started = []
                _stop_guard(self._guard)
                self._guard = None


def _descendants(roots: Sequence[int]) -> list[int]:
    """Every live descendant of the processes ``roots`` (read from /proc; empty elsewhere)."""
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc") if os.path.isdir("/proc") else []:
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(d))
    out, todo = [], [c for r in roots for c in children.get(r, [])]
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo += children.get(pid, [])
    return out


def _end_local_instance(pids: Sequence[int], grace: float = 5.0) -> None:
    """After ``ray.shutdown()``: end what is left of the instance's processes (its dashboard and
    runtime-env agents may outlive it), SIGTERM first, SIGKILL after ``grace`` seconds."""
    import signal
    import time

    def alive(pid: int) -> bool:
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
        except OSError:
            return False

    left = [p for p in pids if alive(p)]
    for p in left:
        with contextlib.suppress(OSError):
            os.kill(p, signal.SIGTERM)
    deadline = time.monotonic() + grace
    while left and time.monotonic() < deadline:
        time.sleep(0.05)
        left = [p for p in left if alive(p)]
    for p in left:
        with contextlib.suppress(OSError):
            os.kill(p, signal.SIGKILL)
    if left:
        log.warning("sweep: %d Ray process(es) did not end within %g s of SIGTERM: killed", len(left), grace)


#: The guard of a local Ray instance: it waits for its parent (the command) to close its stdin;
#: if the command ends without saying "done" (killed), it ends the instance's processes that are
#: still the same processes (their start times checked), SIGTERM then SIGKILL.
_GUARD = r"""
import os, signal, sys, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
def started(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            st = f.read().rsplit(")", 1)[1].split()
        return None if st[0] in ("Z", "X") else st[19]
    except (OSError, IndexError):
        return None
procs = [(int(p), t) for p, t in (a.split(":", 1) for a in sys.argv[1:])]
if sys.stdin.buffer.read().strip() == b"done":
    sys.exit(0)
for sig, wait in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 1.0)):
    left = [p for p, t in procs if started(p) == t]
    for p in left:
        try:
            os.kill(p, sig)
        except OSError:
            pass
    deadline = time.monotonic() + wait
    while any(started(p) == t for p, t in procs) and time.monotonic() < deadline:
        time.sleep(0.05)
"""


def _start_time(pid: int) -> str | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _start_guard(pids: Sequence[int]) -> subprocess.Popen[bytes] | None:
    """A process, in its own session (no signal to this process group reaches it), that ends
    ``pids`` when this process dies without :func:`_stop_guard`."""
    marked = [f"{p}:{t}" for p in pids if (t := _start_time(p)) is not None]
    try:
        return subprocess.Popen([sys.executable, "-c", _GUARD, *marked], stdin=subprocess.PIPE,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True, close_fds=True)
    except OSError as exc:
        log.warning("sweep: no guard for the local Ray instance (%s); if this process is killed, "
                    "`ray stop` ends what it leaves", exc)
        return None


def _stop_guard(guard: subprocess.Popen[bytes] | None) -> None:
    if guard is None or guard.stdin is None:
        return
    with contextlib.suppress(OSError):
        guard.stdin.write(b"done\n")
        guard.stdin.close()
    with contextlib.suppress(subprocess.TimeoutExpired):
        guard.wait(timeout=5)


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """BackendError unless something accepts a TCP connection at ``host:port`` (``ray://host:port``).

    Ray's own error for an address where nothing listens can be about something else (a missing
    auth token, a timeout after a minute); a plain connection attempt says what is wrong at once.
    ``auto`` and addresses without a port are left to Ray.
    """
    rest = address.split("://", 1)[-1]
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not host:
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise BackendError(
            f"cannot reach the Ray cluster at {address!r}: {why} (is a Ray head running there? `ray start "
            "--head` prints its address); or run on this machine with --backend local"
        ) from None


def make_backend(name: str, workers: int, address: str | None = None, task: Task = run_case) -> Backend:
    """The backend called ``name`` (``local``, ``ray``; ``serial`` for in-process)."""
    if address and name != "ray":
        raise ConfigError("--address names a Ray cluster: it needs --backend ray")
    if name == "local":
        return LocalBackend(workers, task)
    if name == "ray":
        return RayBackend(workers, address, task)
    if name == "serial":
        return SerialBackend(workers, task)
    raise ConfigError(f"unknown backend {name!r}; valid: {', '.join(BACKENDS)}")
