"""Where episode-parallel jobs run: local worker processes (the default) or a Ray cluster,
behind one interface.

An :class:`Executor` runs independent calls ``fn(*args)`` and yields ``(index, result)`` as
they finish, in any order; the callers key results by episode seed, so the numbers do not
depend on where or in which order the calls ran. A call whose worker process dies (killed, out
of memory, a lost node) runs again, up to ``retries`` times: its result is taken once, and
:attr:`Executor.report` counts the reruns and says so on stderr. The report also counts the
episodes each node played (the ``weights`` of the calls), for the run's summary.

* :class:`LocalExecutor`: a ``ProcessPoolExecutor`` of ``workers`` spawned processes (one
  in-process for ``workers=1``); a pool whose worker died is replaced for the calls left.
* :class:`RayExecutor`: Ray tasks (``ray.remote`` with Ray's own ``max_retries``) on the
  cluster at ``address``: ``"auto"`` joins the one running on this machine, or starts a fresh
  local Ray when none is; a ``host:port`` that does not answer is refused before any work.
  Ray is an optional extra (``pip install 'scara-pdm[ray]'``); every node needs the same
  environment, and the files a job names (estimators, agents) at the same paths.

:func:`active` makes an executor the one that :func:`agents.policy_specs.run_specs` uses when none
is passed, so that a whole evaluation runs on it without threading it through every call.
"""

from __future__ import annotations

import signal
import socket
import sys
import threading
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

#: The executors a command may name (``--executor``).
EXECUTORS = ("local", "ray")
#: Reruns of one call after its worker died, by default.
DEFAULT_RETRIES = 3
#: Seconds to wait for a Ray head's port to answer before the address is refused.
CONNECT_TIMEOUT_S = 5.0


@dataclass
class ExecutorReport:
    """What ran where: episodes per node (``nodes``), calls rerun after a worker died
    (``reruns``) and the messages that said so (``events``)."""

    executor: str
    nodes: Counter = field(default_factory=Counter)
    reruns: int = 0
    events: list[str] = field(default_factory=list)

    def note(self, message: str) -> None:
        """Record ``message`` and print it on stderr (above any progress bar)."""
        from tqdm.auto import tqdm

        self.events.append(message)
        tqdm.write(message, file=sys.stderr)

    def shares(self) -> dict[str, float]:
        """Each node's share of the episodes played, in [0, 1]."""
        total = sum(self.nodes.values())
        return {node: n / total for node, n in self.nodes.most_common()} if total else {}

    def summary(self) -> str:
        """Lines for the run's end: the per-node share of the episodes and the reruns."""
        total = sum(self.nodes.values())
        parts = [
            f"{node} {share:.0%} ({self.nodes[node]})" for node, share in self.shares().items()
        ]
        lines = [f"{self.executor} executor: {total} episodes; per node: " + ", ".join(parts)]
        if self.reruns:
            lines.append(
                f"{self.reruns} call(s) rerun after a worker died: no episode lost or counted twice"
            )
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "executor": self.executor,
            "episodes_per_node": dict(self.nodes.most_common()),
            "reruns": self.reruns,
            "events": list(self.events),
        }


def check_retries(value: object) -> int:
    """``value`` if it is an integer >= 0, else a ``ValueError`` naming ``retries``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"retries must be an integer >= 0, got {value!r}")
    return value


_INITIALISED: set[Any] = set()  # the per-process initialisers already run in this worker


def _initialise(init: Callable[[], None] | None) -> None:
    if init is not None and init not in _INITIALISED:
        init()
        _INITIALISED.add(init)


class Executor:
    """Runs independent calls; see the module's docstring. Subclasses implement :meth:`run`."""

    kind = "executor"

    def __init__(self, retries: int = DEFAULT_RETRIES) -> None:
        self.retries = check_retries(retries)
        self.report = ExecutorReport(self.kind)

    def run(
        self,
        fn: Callable[..., Any],
        calls: Sequence[tuple],
        *,
        weights: Sequence[int] | None = None,
        init: Callable[[], None] | None = None,
        cpus: int = 1,
    ) -> Iterator[tuple[int, Any]]:
        """``(index, fn(*calls[index]))`` for every call, as they finish; ``weights`` (default
        1 each) are the episodes of each call, counted per node; ``init`` runs once per worker
        process before its first call (a module-level function); ``cpus``: the CPUs one call
        takes (a call that starts processes of its own), which Ray reserves for it."""
        raise NotImplementedError

    def close(self) -> None:
        """Let go of the executor's resources (nothing for most)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------
# Local processes
# --------------------------------------------------------------------------------------
def pool_worker_init(init: Callable[[], None] | None) -> None:
    """A pool worker: Ctrl-C left to the parent, which stops the pool (a worker's own
    KeyboardInterrupt would print its traceback), then ``init``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _initialise(init)


@contextmanager
def ctrl_c_deferred() -> Iterator[None]:
    """Ctrl-C held back for the block and raised after it. A process started in the block
    inherits the blocked signal (a terminal's Ctrl-C reaches the whole process group, and a
    spawned worker not yet past its initializer would print a traceback), and a Ctrl-C that
    another thread takes meanwhile is remembered instead of interrupting a worker's start."""
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not (
        threading.main_thread()
    ):
        yield
        return
    pending: list[int] = []
    handler = signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a held-back one arrives here
        signal.signal(signal.SIGINT, handler)
    if pending:
        raise KeyboardInterrupt


def stop_pool(pool: Any) -> None:
    """Stop a ``ProcessPoolExecutor`` now: its queued tasks cancelled, its workers (which
    ignore Ctrl-C) terminated rather than waited for."""
    workers = list((getattr(pool, "_processes", None) or {}).values())  # no public handle;
    for proc in workers:  # first, so that no worker still starting up reads a closed pipe
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)  # and shutdown lets go of it


class LocalExecutor(Executor):
    """``workers`` spawned processes on this machine (in-process for ``workers=1``)."""

    kind = "local"

    def __init__(self, workers: int = 2, retries: int = DEFAULT_RETRIES) -> None:
        from agents.workers import check_workers

        super().__init__(retries)
        self.workers = check_workers(workers)
        self.node = socket.gethostname()

    def run(
        self,
        fn: Callable[..., Any],
        calls: Sequence[tuple],
        *,
        weights: Sequence[int] | None = None,
        init: Callable[[], None] | None = None,
        cpus: int = 1,
    ) -> Iterator[tuple[int, Any]]:
        weights = _weights(weights, calls)
        if not calls:
            return
        if self.workers == 1:
            _initialise(init)
            for i, args in enumerate(calls):
                result = fn(*args)
                self.report.nodes[self.node] += weights[i]
                yield i, result
            return
        yield from self._pooled(fn, calls, weights, init)

    def _pooled(
        self,
        fn: Callable[..., Any],
        calls: Sequence[tuple],
        weights: list[int],
        init: Callable[[], None] | None,
    ) -> Iterator[tuple[int, Any]]:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool

        left = list(range(len(calls)))
        attempts = 0
        while left:
            pool = ProcessPoolExecutor(
                min(self.workers, len(left)),
                mp_context=mp.get_context("spawn"),
                initializer=pool_worker_init,
                initargs=(init,),
            )
            broken = False
            try:
                with ctrl_c_deferred():  # the workers start at the submissions
                    futures = {pool.submit(fn, *calls[i]): i for i in left}
                try:
                    for fut in as_completed(futures):
                        i = futures[fut]
                        result = fut.result()
                        left.remove(i)
                        self.report.nodes[self.node] += weights[i]
                        yield i, result
                except BrokenProcessPool:
                    broken = True
            except BaseException:
                stop_pool(pool)
                raise
            if not broken:
                pool.shutdown()
                continue
            stop_pool(pool)
            for fut, i in futures.items():  # calls that finished before the pool broke
                if i in left and fut.done() and not fut.cancelled() and fut.exception() is None:
                    left.remove(i)
                    self.report.nodes[self.node] += weights[i]
                    yield i, fut.result()
            attempts += 1
            if attempts > self.retries:
                raise RuntimeError(
                    f"a worker process died {attempts} times; {len(left)} call(s) not run "
                    f"(retries={self.retries})"
                )
            self.report.reruns += len(left)
            self.report.note(
                f"a worker process died: {len(left)} unfinished call(s) run again in a new pool "
                f"(attempt {attempts + 1} of {self.retries + 1})"
            )


# --------------------------------------------------------------------------------------
# Ray
# --------------------------------------------------------------------------------------
def _ray_attempt() -> int:
    """The attempt of the Ray task this worker runs (0: the first; a rerun after its worker
    died counts up). Ray keeps the number on its core worker, which has no public accessor."""
    import ray

    core = getattr(ray._private.worker.global_worker, "core_worker", None)
    get = getattr(core, "get_current_task_attempt_number", None)
    return int(get()) if get is not None else 0


def _on_ray_node(
    init: Callable[[], None] | None, fn: Callable[..., Any], args: tuple
) -> tuple[str, int, Any]:
    """``fn(*args)`` in a Ray worker, with its node's address and the attempt."""
    import ray

    _initialise(init)
    return ray.util.get_node_ip_address(), _ray_attempt(), fn(*args)


def check_ray_address(address: str) -> str:
    """``address`` (``"auto"`` or ``host:port``) if a Ray head could answer there: a
    ``host:port`` whose port takes no connection within :data:`CONNECT_TIMEOUT_S` is refused
    with a ``ConnectionError`` that names it."""
    if not isinstance(address, str) or not address:
        raise ValueError(f"ray_address must be 'auto' or host:port, got {address!r}")
    if address == "auto":
        return address
    target = address.removeprefix("ray://")
    host, sep, port = target.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"ray_address must be 'auto' or host:port, got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), CONNECT_TIMEOUT_S):
            pass
    except OSError as err:
        raise ConnectionError(
            f"no Ray cluster answers at ray_address {address!r} ({err}); start one with "
            f"`ray start --head --port {port}` or pass --ray-address auto"
        ) from None
    return address


_JOINED: dict[str, str] = {}  # the address this process's Ray connection was made with


class RayExecutor(Executor):
    """Ray tasks on the cluster at ``address`` (see the module's docstring); ``workers`` is
    the number of CPUs of a fresh local Ray (a running cluster brings its own)."""

    kind = "ray"

    def __init__(
        self, address: str = "auto", workers: int = 2, retries: int = DEFAULT_RETRIES
    ) -> None:
        from agents.workers import check_workers

        super().__init__(retries)
        self.address = check_ray_address(address)
        self.workers = check_workers(workers)
        if not ray_available():
            raise ValueError("executor 'ray' needs Ray: pip install 'scara-pdm[ray]'")
        import ray

        self.ray = ray
        self.started_local = False
        self._connect()

    def _connect(self) -> None:
        ray = self.ray
        if ray.is_initialized():
            joined = _JOINED.get("address")
            if self.address != "auto" and joined not in (None, self.address):
                raise ValueError(
                    f"ray_address {self.address!r}: this process has joined the Ray cluster at "
                    f"{joined!r} already (a process joins one cluster)"
                )
            return
        _JOINED["address"] = self.address
        try:
            ray.init(address=self.address, log_to_driver=False)
        except ConnectionError:
            if self.address != "auto":
                raise ConnectionError(
                    f"Ray would not connect to the cluster at ray_address {self.address!r} "
                    "(its port is open); a cluster with token authentication needs "
                    "RAY_AUTH_MODE=token and its token (~/.ray/auth_token or RAY_AUTH_TOKEN) "
                    "here too"
                ) from None
            # no cluster on this machine: a fresh local Ray of ``workers`` CPUs
            ray.init(num_cpus=self.workers, log_to_driver=False, include_dashboard=False)
            self.started_local = True

    def cluster_cpus(self) -> int:
        """The CPUs the cluster offers (what bounds the tasks running at once)."""
        return int(self.ray.cluster_resources().get("CPU", 0))

    def run(
        self,
        fn: Callable[..., Any],
        calls: Sequence[tuple],
        *,
        weights: Sequence[int] | None = None,
        init: Callable[[], None] | None = None,
        cpus: int = 1,
    ) -> Iterator[tuple[int, Any]]:
        ray = self.ray
        weights = _weights(weights, calls)
        task = ray.remote(num_cpus=cpus, max_retries=self.retries, retry_exceptions=False)(
            _on_ray_node
        )
        fn_ref = ray.put(fn)
        refs = {task.remote(init, fn_ref, args): i for i, args in enumerate(calls)}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    i = refs[ref]
                    node, attempt, result = ray.get(ref)
                    if attempt:
                        self.report.reruns += attempt
                        self.report.note(
                            f"a Ray worker died: call {i} ran again ({attempt} rerun(s)), its "
                            "result counted once"
                        )
                    self.report.nodes[node] += weights[i]
                    yield i, result
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise

    def close(self) -> None:
        """A fresh local Ray started here stops with the executor; a cluster stays up."""
        if self.started_local and self.ray.is_initialized():
            self.ray.shutdown()
            self.started_local = False
            _JOINED.clear()


def _weights(weights: Sequence[int] | None, calls: Sequence[tuple]) -> list[int]:
    if weights is None:
        return [1] * len(calls)
    if len(weights) != len(calls):
        raise ValueError(f"weights must have one entry per call ({len(calls)}), got {len(weights)}")
    return [int(w) for w in weights]


def check_executor(kind: object, ray_address: str = "auto") -> str:
    """``kind`` if it is one of :data:`EXECUTORS` and can run here: Ray installed for
    ``"ray"``, and its ``ray_address`` answering (:func:`check_ray_address`); else a
    ``ValueError`` (or ``ConnectionError``) that says which and how to mend it."""
    if kind not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {kind!r}")
    if kind == "ray":
        if not ray_available():
            raise ValueError("executor 'ray' needs Ray: pip install 'scara-pdm[ray]'")
        check_ray_address(ray_address)
    return kind


def make_executor(
    kind: str = "local",
    *,
    workers: int = 2,
    ray_address: str = "auto",
    retries: int = DEFAULT_RETRIES,
) -> Executor:
    """The executor a command's ``--executor``, ``--workers`` and ``--ray-address`` name."""
    if check_executor(kind, ray_address) == "ray":
        return RayExecutor(ray_address, workers, retries)
    return LocalExecutor(workers, retries)


_ACTIVE: list[Executor] = []


@contextmanager
def active(executor: Executor | None) -> Iterator[Executor | None]:
    """``executor`` as the one :func:`current` returns within the block (None: none)."""
    _ACTIVE.append(executor)
    try:
        yield executor
    finally:
        _ACTIVE.pop()


def current() -> Executor | None:
    """The executor of the innermost :func:`active` block, or None."""
    return _ACTIVE[-1] if _ACTIVE else None


def ray_available() -> bool:
    """Whether Ray is installed (the ``ray`` extra)."""
    import importlib.util

    return importlib.util.find_spec("ray") is not None


__all__ = [
    "DEFAULT_RETRIES",
    "EXECUTORS",
    "Executor",
    "ExecutorReport",
    "LocalExecutor",
    "RayExecutor",
    "active",
    "check_executor",
    "check_ray_address",
    "ctrl_c_deferred",
    "current",
    "make_executor",
    "ray_available",
    "stop_pool",
]
