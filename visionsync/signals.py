"""Signals handled like Ctrl-C, and worker processes that end with their parent.

:func:`handle_signals` makes SIGTERM (and SIGHUP) raise :class:`Terminated` in the main thread,
as SIGINT raises ``KeyboardInterrupt``; ``Terminated`` *is* a ``KeyboardInterrupt``, so every
cleanup that runs for Ctrl-C (temporary folders and files removed, videos discarded, worker
pools ended) runs for ``kill`` too. The command line exits with 128 + the signal number (130 for
SIGINT, 143 for SIGTERM). A second signal while that cleanup runs is ignored, so the cleanup
finishes; :func:`deferred` holds a signal back over a few system calls that must not be split
(publishing a result folder).

:func:`worker_pool` is a spawn ``ProcessPoolExecutor`` whose workers ignore SIGINT (the parent
handles Ctrl-C for the whole process group), exit within a fraction of a second when their
parent dies (a watchdog thread started by the pool's initializer), and are terminated when the
``with`` block is left by an exception or a signal.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # multiprocessing is imported where a pool starts, not by every command
    from concurrent.futures import ProcessPoolExecutor

__all__ = [
    "Terminated",
    "handle_signals",
    "deferred",
    "keep_signal_handlers",
    "note_published",
    "published",
    "ignore_signals",
    "exit_status",
    "signal_name",
    "worker_pool",
    "PARENT_POLL_S",
]

#: How often a worker checks that its parent is alive [s].
PARENT_POLL_S = 0.2

_HANDLED = tuple(s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None))
                 if s is not None)


class Terminated(KeyboardInterrupt):
    """The process was asked to stop by a signal other than SIGINT (SIGTERM, SIGHUP).

    Attributes:
        signum: the signal number.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal_name(signum))
        self.signum = signum


def signal_name(signum: int) -> str:
    """``"SIGTERM"`` for 15, and so on."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def exit_status(exc: KeyboardInterrupt) -> int:
    """128 + the signal number: 130 for SIGINT (a plain ``KeyboardInterrupt``), 143 for SIGTERM.

    A library that turns the exception raised by the handler into a plain ``KeyboardInterrupt``
    (Ray does, from inside its C++ waits) does not change the status: the signal the handler
    received is the one counted."""
    return 128 + int(getattr(exc, "signum", None) or _State.signum or signal.SIGINT)


def received_signal() -> int | None:
    """The signal the handler turned into an exception in this block, or None.

    A library may turn that exception into one of its own on the way out (ctypes, when the signal
    lands while it converts an argument, raises ``ArgumentError: argument 1: Terminated:
    SIGTERM``); the command still ends as the signal asked."""
    return _State.signum


class _State:
    raised = False  # a signal already turned into an exception: later ones are ignored
    deferring = 0
    pending: int | None = None
    signum: int | None = None  # the signal that was turned into an exception
    active = False  # inside handle_signals (a command runs)
    published: list[str] = []  # what the command has published so far (note_published)


def note_published(paths: list[str]) -> None:
    """Record that the running command has published these outputs (complete, in place): a
    signal that stops it afterwards says so (:func:`published`), instead of a bare "terminated"
    that reads as "nothing was written"."""
    if _State.active:
        _State.published.extend(p for p in paths if p not in _State.published)


def published() -> list[str]:
    """What the running command has published (:func:`note_published`), in order."""
    return list(_State.published)


def _exception(signum: int) -> KeyboardInterrupt:
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)


def _handler(signum: int, frame: FrameType | None) -> None:
    if _State.raised:
        return
    if _State.deferring:
        _State.pending = signum
        return
    _State.raised, _State.signum = True, signum
    raise _exception(signum)


@contextmanager
def handle_signals() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP raise in the main thread for the duration of the block.

    Outside the main thread (where Python cannot install handlers) the block runs unchanged.
    The previous handlers are restored afterwards.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous: dict[int, Any] = {}
    _State.raised, _State.deferring, _State.pending, _State.signum = False, 0, None, None
    _State.active, _State.published = True, []
    try:
        for s in _HANDLED:
            previous[s] = signal.signal(s, _handler)
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        _State.raised, _State.deferring, _State.pending, _State.signum = False, 0, None, None
        _State.active, _State.published = False, []


def ignore_signals() -> None:
    """SIGINT, SIGTERM and SIGHUP ignored from now on: for a process whose command has finished
    and which only exits now (its status is the command's; a signal during the interpreter's
    teardown would otherwise end it silently, with no line and another status)."""
    for s in _HANDLED:
        signal.signal(s, signal.SIG_IGN)


@contextmanager
def keep_signal_handlers() -> Iterator[None]:
    """The handlers of SIGINT, SIGTERM and SIGHUP as they were before the block, put back after it:
    a library that installs its own (Ray's, which dumps a stack trace and aborts on SIGTERM) does
    not take the command's signals away from it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in _HANDLED}
    try:
        yield
    finally:
        for s, h in previous.items():
            if h is not None:
                signal.signal(s, h)


@contextmanager
def deferred() -> Iterator[None]:
    """Hold back a signal that arrives inside the block; it is raised when the block ends."""
    _State.deferring += 1
    try:
        yield
    except BaseException:
        _State.deferring -= 1
        raise
    _State.deferring -= 1
    if not _State.deferring and _State.pending is not None:
        signum, _State.pending = _State.pending, None
        _State.raised, _State.signum = True, signum
        raise _exception(signum)


# ---------------------------------------------------------------------------- worker processes
def _watch_parent(parent: int) -> None:
    while True:
        if os.getppid() != parent:
            os._exit(128 + signal.SIGTERM)  # orphaned: the parent died without ending us
        time.sleep(PARENT_POLL_S)


def _worker_init(parent: int, init: Callable[[], None] | None = None) -> None:
    """Initializer of :func:`worker_pool`'s workers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the group; the parent decides
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    threading.Thread(target=_watch_parent, args=(parent,), name="parent-watchdog", daemon=True).start()
    if init is not None:
        init()


def _end(pool: ProcessPoolExecutor) -> None:
    # ProcessPoolExecutor offers no public way to stop tasks that already run (before 3.14):
    # cancel what waits, then terminate the worker processes themselves.
    running = getattr(pool, "_processes", None)
    processes = list(running.values()) if isinstance(running, dict) else []
    pool.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + 5.0
    for p in processes:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(1.0)


def _start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker (if it is not running) with SIGHUP blocked.

    The tracker ignores SIGINT and SIGTERM, so that it outlives its users' cleanup, but not SIGHUP:
    a closed terminal killed it, the pool's cleanup started a new one, and that one printed a
    ``KeyError`` traceback for every semaphore it was told to forget. A signal mask is inherited,
    and the tracker unblocks only the two it ignores, so SIGHUP stays blocked in it.
    """
    if not hasattr(signal, "SIGHUP") or not hasattr(signal, "pthread_sigmask"):
        return
    from multiprocessing import resource_tracker

    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGHUP})
    try:
        resource_tracker.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextmanager
def worker_pool(workers: int, init: Callable[[], None] | None = None) -> Iterator[ProcessPoolExecutor]:
    """A spawn process pool whose workers never outlive the block or the parent process.

    Args:
        workers: number of processes (>= 1).
        init: called in each worker after the signal set-up (a picklable module-level function).
    """
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    _start_resource_tracker()
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(), init))
    try:
        yield pool
    except BaseException:
        _end(pool)
        raise
    pool.shutdown(wait=True)
