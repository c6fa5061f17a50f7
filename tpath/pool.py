"""A local process pool that survives its workers dying.

``concurrent.futures.ProcessPoolExecutor`` marks the whole pool broken when
one worker dies; a batch of CAM parts must instead record that one part as
failed and go on. :class:`ProcessPool` keeps one duplex pipe per worker
process (``spawn`` context, so no Taichi state is forked), knows which task
each worker runs, and

- kills a worker whose task runs past ``timeout_s`` (SIGKILL) and reports
  the task as timed out;
- notices a worker that died (``os._exit``, a signal, the OOM killer) from
  its process sentinel and reports its task as failed with the exit status;
- starts a replacement worker in both cases.

Each worker calls ``initializer(*initargs)`` once (tpath's batch uses it to
initialise Taichi with a capped thread count), then ``fn(arg)`` per task.
``fn`` and ``initializer`` must be importable module-level functions.
An exception raised by ``fn`` is caught in the worker and reported as the
task's error (``"TypeName: message"``, with the traceback alongside).

On Linux the workers ask the kernel for SIGKILL when the parent dies
(``PR_SET_PDEATHSIG``), so a parent killed with ``kill -9`` leaves no
orphan workers finishing parts behind its back.
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing as mp
import os
import signal
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from multiprocessing.connection import wait as _wait
from typing import Any

from .errors import TpathError

log = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1


class PoolError(TpathError):
    """The pool cannot start workers (every start failed)."""


@dataclass
class TaskOutcome:
    """What became of one task.

    ``ok`` is True when ``fn`` returned; ``value`` is its return value.
    Otherwise ``error`` is a one-line reason and ``kind`` says which:
    ``"exception"``, ``"timeout"`` or ``"died"``.
    """

    task_id: Any
    ok: bool
    value: Any = None
    error: str | None = None
    kind: str = "ok"
    traceback: str | None = None
    elapsed_s: float = 0.0
    worker_pid: int | None = None


@dataclass
class _Worker:
    proc: Any
    conn: Any
    ready: bool = False
    task_id: Any = None
    started: float = 0.0
    born: float = field(default_factory=time.monotonic)

    @property
    def busy(self) -> bool:
        return self.task_id is not None


def _set_parent_death_signal() -> None:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: orphans exit at EOF instead
        pass


def _worker_main(conn, fn, initializer, initargs, parent_pid: int) -> None:
    """Body of a worker process: init once, then serve tasks until EOF/None."""
    _set_parent_death_signal()
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    try:
        if initializer is not None:
            initializer(*initargs)
    except Exception as exc:
        conn.send(("init_error", _one_line(exc), traceback.format_exc()))
        return
    conn.send(("ready", os.getpid()))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        task_id, arg = msg
        t0 = time.perf_counter()
        try:
            value = fn(arg)
        except Exception as exc:
            reply = ("error", task_id, _one_line(exc), traceback.format_exc(), time.perf_counter() - t0)
        else:
            reply = ("done", task_id, value, None, time.perf_counter() - t0)
        try:
            conn.send(reply)
        except (EOFError, OSError, BrokenPipeError):
            return
        except Exception as exc:  # the value does not pickle
            conn.send(("error", task_id, f"result not transferable: {_one_line(exc)}", None, reply[-1]))


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _death_reason(exitcode: int | None) -> str:
    if exitcode is None:
        return "worker process died"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        hint = " (out of memory?)" if -exitcode == signal.SIGKILL else ""
        return f"worker process died: killed by {name}{hint}"
    return f"worker process died: exit code {exitcode}"


class ProcessPool:
    """Run ``fn(arg)`` over tasks on ``n_workers`` local processes.

    Parameters
    ----------
    fn : callable
        Module-level function of one argument; its return value must pickle.
    n_workers : int
        Worker processes (at least 1).
    initializer, initargs
        Called once in each worker before its first task.
    timeout_s : float, optional
        Per-task wall-clock limit in seconds, counted from the moment the
        task is handed to a worker that has finished its initializer.
    env : dict, optional
        Environment variables set for the worker processes (e.g. thread
        caps of OpenMP/BLAS, read at interpreter start).
    max_start_failures : int
        Consecutive worker starts that fail (initializer raised, or died
        before being ready) before the pool gives up with :class:`PoolError`.
    """

    def __init__(
        self,
        fn: Callable[[Any], Any],
        n_workers: int,
        *,
        initializer: Callable[..., Any] | None = None,
        initargs: tuple = (),
        timeout_s: float | None = None,
        env: dict[str, str] | None = None,
        max_start_failures: int = 3,
    ):
        if n_workers < 1:
            raise ValueError(f"n_workers: expected >= 1, got {n_workers}")
        if timeout_s is not None and not timeout_s > 0:
            raise ValueError(f"timeout_s: expected > 0, got {timeout_s}")
        self.fn = fn
        self.n_workers = int(n_workers)
        self.initializer = initializer
        self.initargs = tuple(initargs)
        self.timeout_s = timeout_s
        self.env = dict(env or {})
        self.max_start_failures = max_start_failures
        self._ctx = mp.get_context("spawn")
        self._workers: list[_Worker] = []
        self._start_failures = 0
        self.n_started = 0
        self.n_replaced = 0
        self.first_ready_s: float | None = None
        self._t_created = time.monotonic()

    # -- worker lifecycle -----------------------------------------------------
    def _spawn(self) -> _Worker:
        parent_conn, child_conn = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(
            target=_worker_main,
            args=(child_conn, self.fn, self.initializer, self.initargs, os.getpid()),
            name=f"tpath-worker-{self.n_started}",
            daemon=True,
        )
        saved = {k: os.environ.get(k) for k in self.env}
        os.environ.update(self.env)
        try:
            proc.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        child_conn.close()
        self.n_started += 1
        w = _Worker(proc=proc, conn=parent_conn)
        self._workers.append(w)
        log.debug("started worker pid %s", proc.pid)
        return w

    def _discard(self, w: _Worker, *, kill: bool) -> None:
        if kill and w.proc.is_alive():
            w.proc.kill()
        w.proc.join(timeout=5)
        try:
            w.conn.close()
        except OSError:
            pass
        if w in self._workers:
            self._workers.remove(w)

    def _start_failed(self, w: _Worker, reason: str) -> None:
        self._discard(w, kill=True)
        self._start_failures += 1
        log.warning("worker failed to start: %s", reason)
        if self._start_failures >= self.max_start_failures:
            self.close()
            raise PoolError(f"local workers cannot start ({self._start_failures} tries): {reason}")

    def close(self) -> None:
        """Stop all workers (idle ones get a clean stop, busy ones are killed)."""
        for w in list(self._workers):
            if not w.busy and w.proc.is_alive():
                try:
                    w.conn.send(None)
                except OSError:
                    pass
        deadline = time.monotonic() + 2.0
        for w in list(self._workers):
            if not w.busy:
                w.proc.join(timeout=max(0.0, deadline - time.monotonic()))
            self._discard(w, kill=True)

    def __enter__(self) -> ProcessPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- running ----------------------------------------------------------------
    def imap_unordered(self, tasks: Iterable[tuple[Any, Any]]) -> Iterator[TaskOutcome]:
        """Yield a :class:`TaskOutcome` per ``(task_id, arg)`` as each finishes.

        Tasks are pulled from the iterable lazily, one per idle worker, so a
        generator of large arguments is never materialised. Workers are
        started only as many as there are tasks to run.
        """
        source = iter(tasks)
        queue: deque[tuple[Any, Any]] = deque()
        exhausted = False

        def refill() -> None:
            nonlocal exhausted
            while not exhausted and len(queue) < self.n_workers:
                try:
                    queue.append(next(source))
                except StopIteration:
                    exhausted = True

        refill()
        while True:
            refill()
            busy = [w for w in self._workers if w.busy]
            if not queue and not busy:
                return
            # keep enough workers: one per task that waits or runs, at most n
            want = min(self.n_workers, len(queue) + len(busy))
            while len(self._workers) < want:
                self._spawn()
            # hand tasks to idle ready workers
            for w in self._workers:
                if queue and w.ready and not w.busy:
                    task_id, arg = queue.popleft()
                    try:
                        w.conn.send((task_id, arg))
                    except (OSError, BrokenPipeError):
                        queue.appendleft((task_id, arg))  # died while idle: the sentinel tells
                        continue
                    w.task_id, w.started = task_id, time.monotonic()
            # wait for a message, a death, or the nearest deadline
            timeout = None
            now = time.monotonic()
            if self.timeout_s is not None:
                deadlines = [w.started + self.timeout_s for w in self._workers if w.busy]
                if deadlines:
                    timeout = max(0.0, min(deadlines) - now)
            objs: dict[Any, _Worker] = {}
            for w in self._workers:
                objs[w.conn] = w
                objs[w.proc.sentinel] = w
            ready = _wait(list(objs), timeout=timeout)
            handled: set[int] = set()
            for obj in ready:
                w = objs[obj]
                if id(w) in handled or w not in self._workers:
                    continue
                if obj is w.conn:
                    outcome = self._receive(w)
                else:
                    # the process ended; a last message may still be in the pipe
                    outcome = self._receive(w) if w.conn.poll() else self._died(w)
                if outcome is not None:
                    handled.add(id(w))
                    yield outcome
            # timeouts
            if self.timeout_s is not None:
                now = time.monotonic()
                for w in list(self._workers):
                    if w.busy and now - w.started >= self.timeout_s:
                        task_id, elapsed = w.task_id, now - w.started
                        pid = w.proc.pid
                        log.warning("task %s timed out after %.1f s; killing worker %s", task_id, elapsed, pid)
                        self._discard(w, kill=True)
                        self.n_replaced += 1
                        yield TaskOutcome(
                            task_id, False, error=f"timed out after {self.timeout_s:g} s", kind="timeout",
                            elapsed_s=elapsed, worker_pid=pid,
                        )

    def _receive(self, w: _Worker) -> TaskOutcome | None:
        try:
            msg = w.conn.recv()
        except (EOFError, OSError):
            return self._died(w)
        tag = msg[0]
        if tag == "ready":
            w.ready = True
            self._start_failures = 0
            if self.first_ready_s is None:
                self.first_ready_s = time.monotonic() - self._t_created
            return None
        if tag == "init_error":
            self._start_failed(w, msg[1])
            return None
        _, task_id, payload, tb, elapsed = msg
        w.task_id = None
        if tag == "done":
            return TaskOutcome(task_id, True, value=payload, elapsed_s=elapsed, worker_pid=w.proc.pid)
        return TaskOutcome(
            task_id, False, error=payload, kind="exception", traceback=tb, elapsed_s=elapsed, worker_pid=w.proc.pid
        )

    def _died(self, w: _Worker) -> TaskOutcome | None:
        w.proc.join(timeout=5)
        reason = _death_reason(w.proc.exitcode)
        if not w.ready:
            self._start_failed(w, reason)
            return None
        task_id, started, pid = w.task_id, w.started, w.proc.pid
        self._discard(w, kill=True)
        if task_id is None:
            log.warning("idle worker %s ended (%s)", pid, reason)
            return None
        self.n_replaced += 1
        log.warning("task %s: %s", task_id, reason)
        return TaskOutcome(
            task_id, False, error=reason, kind="died", elapsed_s=time.monotonic() - started, worker_pid=pid
        )
