"""The Ray executor: each queued run becomes one Ray task that runs the same ``work_loop``.

- Without an address a local Ray instance starts in this process (and stops with it);
  with one (``--ray-address auto`` or ``ray://head:10001`` …) the runs go to that cluster.
- Each task asks for the resources its run needs (``Family.resources``), so Ray packs
  runs onto nodes; the task claims exactly its run, under a worker name the driver chose.
- Progress events travel back through one small actor the driver drains, placed on the
  driver's own node (the driver dies with that node anyway), so that no worker node's death
  takes it along; one that is lost all the same is rebuilt.
- Before joining a cluster the driver probes its address: nothing listening, or a token the
  cluster refuses, is a one-line error in seconds instead of Ray's minutes of GCS warnings.
  Ray's own log lines (the workers' output, the raylets' ``[state-dump]``) stay in Ray's log
  folder on each node (``log_to_driver`` off), and what the cluster publishes to drivers (a
  raylet that died, with its log's last lines) goes to ``trl-driver-<pid>.log`` there; trl's
  progress display and its one line per lost task are all the terminal shows.
- A task that dies with its worker or node has its run requeued at once (the driver
  knows the task is gone) and resubmitted; the new attempt resumes from the run's last
  checkpoint, which the run storage makes reachable from any node.
- A task cut off from the store past its run's lease (its host's link down: Ray may mark the
  node dead and still never fail the task, whose reply cannot come) has its run requeued by
  the lease and resubmitted without it: the driver looks for runs silent past their lease
  every heartbeat period (:meth:`_Dispatch.reclaim_stale`). Should the old task come back,
  the store fences it: it writes nothing more.
- Ctrl-C (or SIGTERM) cancels the tasks: Ray raises KeyboardInterrupt inside them, the
  worker marks its run interrupted, exactly as in the local pool.
- No secret in what Ray holds: tasks get the store URL without its password
  (``store.engine.without_password``); each node's worker connects with libpq's own password
  sources on that node (``~/.pgpass``, ``PGPASSFILE``, ``PGPASSWORD``), which the driver checks
  on every node before anything is queued (:func:`check_nodes_reach_store`). The driver's
  command line, which Ray records as the job's entrypoint, is recorded with the store's
  secrets masked. A local instance (no address) is this machine: its workers are given the
  password in their environment (``PGPASSWORD``), never in an argument.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from tactile_rl.errors import TrlError
from tactile_rl.runner.events import EmitFn, Event, WorkerLog
from tactile_rl.runner.executor import Executor, requeue_dead_worker
from tactile_rl.runner.worker import THREAD_VARS, WorkerConfig, work_loop
from tactile_rl.store import RunStatus, Store, StoreError, display_url, worker_name
from tactile_rl.store.engine import without_password
from tactile_rl.store.urls import scrub

RESCAN_S = 5.0
"""How often ``trl worker --executor ray`` looks for runs queued after it started."""

CANCEL_GRACE_S = 30.0
"""How long a cancelled task may take to mark its run interrupted."""

PROBE_TIMEOUT_S = 5.0
"""How long the driver waits for a TCP answer from the cluster's address."""

DRAIN_TIMEOUT_S = 30.0
"""How long one drain of the events actor may wait; a slower one is asked again next time."""

AUTH_HELP = ("run trl with RAY_AUTH_MODE=token and the head's token: RAY_AUTH_TOKEN_PATH=<a copy of the "
             "head's ~/.ray/auth_token> or RAY_AUTH_TOKEN=<its contents> (see docs/cluster.md, step 4)")

STORE_PROBE_TIMEOUT_S = 120.0
"""How long the driver waits for every node to say whether it can open the store; a node
that has not answered by then is left to its runs to report."""

STORE_HELP = ("give every node the store's password through libpq on that node: a ~/.pgpass line "
              "(host:port:database:user:password, mode 0600) for the user running `ray start`, or "
              "PGPASSFILE=<such a file> in its environment (see docs/cluster.md, step 1)")

FORWARDED_ENV = ("TRL_FAMILY_MODULES", "TRL_SCRATCH", *THREAD_VARS)
"""Environment variables of the driver that Ray workers on every node must see."""


class RayUnavailable(TrlError, RuntimeError):
    """Ray is not installed, or the cluster cannot be reached / used with this store."""


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RayUnavailable(
            "--executor ray needs Ray: pip install 'tactile-rl[cluster]' (or pip install 'ray==2.60.1')"
        ) from None
    return ray


@dataclass(frozen=True)
class ClusterInfo:
    nodes: int
    """Alive nodes."""
    hosts: int
    """Distinct node addresses among them."""
    max_node_cpus: float
    """CPUs of the largest node."""
    cpus: float
    """CPUs in the whole cluster."""


def cluster_info(ray: Any) -> ClusterInfo:
    alive = [n for n in ray.nodes() if n.get("Alive")]
    cpus = [float(n.get("Resources", {}).get("CPU", 0.0)) for n in alive]
    return ClusterInfo(
        nodes=len(alive),
        hosts=len({n.get("NodeManagerAddress") for n in alive}),
        max_node_cpus=max(cpus, default=0.0),
        cpus=sum(cpus),
    )


def check_store_for_cluster(db_url: str, info: ClusterInfo) -> None:
    """A SQLite file is one machine's: refuse it for a cluster of more than one node."""
    from sqlalchemy.engine import make_url

    if make_url(db_url).get_backend_name() == "sqlite" and info.nodes > 1:
        raise RayUnavailable(
            f"--db {db_url}: a SQLite store cannot be shared by a Ray cluster of {info.nodes} nodes; "
            "use PostgreSQL, e.g. --db postgresql+psycopg://user@dbhost/trl (see docs/cluster.md)"
        )


def ray_options(resources: Mapping[str, float]) -> dict[str, Any]:
    """A family's ``{"CPU": 19, "GPU": 0, …}`` as Ray task options."""
    rest = {k: float(v) for k, v in resources.items() if k not in ("CPU", "GPU") and v}
    options: dict[str, Any] = {"num_cpus": float(resources.get("CPU", 1.0)),
                               "num_gpus": float(resources.get("GPU", 0.0))}
    if rest:
        options["resources"] = rest
    return options


class _Said:
    """What went to file descriptor 2 inside :func:`_quiet_stderr`."""

    text = ""

    def last_line(self) -> str:
        lines = [line.strip() for line in self.text.splitlines() if line.strip()]
        return lines[-1] if lines else ""


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[_Said]:
    """Route this process's file descriptor 2 into a temporary file while Ray connects: what its
    C++ core and its loggers write there (retry warnings, a line per second) stays off the
    terminal; the caller reads it back when it needs the cause."""
    said = _Said()
    sys.stderr.flush()
    saved = os.dup(2)
    quiet = logging.getLogger("ray")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield said
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            quiet.setLevel(level)
            sink.seek(0)
            said.text = sink.read().decode(errors="replace")


def auth_error_message(address: str, exc: BaseException | None = None) -> str:
    """One line: the cluster at ``address`` refused this driver's authentication, why, and how to fix it."""
    mode = os.environ.get("RAY_AUTH_MODE", "")
    if mode.lower() != "token":
        return (f"--ray-address {address}: the Ray cluster there requires token authentication and this driver "
                f"sent no token (RAY_AUTH_MODE is {mode or 'not set'}); {AUTH_HELP}")
    if os.environ.get("RAY_AUTH_TOKEN"):
        source = "RAY_AUTH_TOKEN"
    elif os.environ.get("RAY_AUTH_TOKEN_PATH"):
        source = f"RAY_AUTH_TOKEN_PATH={os.environ['RAY_AUTH_TOKEN_PATH']}"
    else:
        source = "~/.ray/auth_token"
    said = str(getattr(exc, "message", "") or "")
    if "no authentication token was found" in said or "cannot be opened" in said:
        return f"--ray-address {address}: RAY_AUTH_MODE=token but this driver has no token ({source} is missing or empty); {AUTH_HELP}"
    return f"--ray-address {address}: the Ray cluster refused this driver's authentication token (from {source}); {AUTH_HELP}"


def _is_auth_failure(exc: BaseException) -> bool:
    """Whether ``exc`` or its causes are Ray refusing the token (``ray.init`` wraps it in a ConnectionError)."""
    seen: BaseException | None = exc
    while seen is not None:
        if type(seen).__name__ == "AuthenticationError" or "InvalidAuthToken" in str(seen):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def _tcp_answers(address: str, host: str, port: int) -> None:
    try:
        with socket.create_connection((host, port), timeout=PROBE_TIMEOUT_S):
            pass
    except OSError as exc:
        why = exc.strerror or str(exc) or type(exc).__name__
        where = "there" if address != "auto" else f"at {host}:{port}, the cluster found on this machine"
        raise RayUnavailable(
            f"--ray-address {address}: no Ray cluster answers {where} ({why}); start its head with "
            f"`ray start --head --port={port}` or give the head's address (see docs/cluster.md, step 4)"
        ) from None


def probe_cluster(address: str) -> None:
    """Before ``ray.init``: a one-line :class:`RayUnavailable` when nothing answers at ``address`` or
    when the cluster refuses this driver's token, in seconds (``ray.init`` itself retries for 20 s
    against a wrong token and for minutes against a closed port, printing a warning each second).
    Anything else is left to ``ray.init`` to report."""
    if address.startswith("ray://"):  # Ray Client: only whether its server listens
        netloc = address.removeprefix("ray://").partition("/")[0]
        host, sep, port = netloc.rpartition(":")
        if not sep:
            host, port = netloc, "10001"
        if not port.isdigit():
            raise RayUnavailable(f"--ray-address {address}: not a cluster address; give ray://host:port, "
                                 "e.g. --ray-address ray://head.internal:10001")
        _tcp_answers(address, host or "127.0.0.1", int(port))
        return
    from ray._private.services import canonicalize_bootstrap_address

    try:
        with _quiet_stderr():
            gcs = canonicalize_bootstrap_address(address)  # auto: the cluster `ray start` left on this machine
    except ConnectionError as exc:
        raise RayUnavailable(f"--ray-address {address}: {exc} (see docs/cluster.md, step 4)") from None
    except ValueError as exc:
        raise RayUnavailable(f"--ray-address {address}: not a cluster address ({exc}); give host:port, "
                             "e.g. --ray-address head.internal:6379, or auto") from None
    if gcs is None:
        return
    host, _, port = gcs.rpartition(":")
    _tcp_answers(address, host, int(port))
    try:
        from ray._private.authentication.authentication_token_setup import (
            ensure_token_if_auth_enabled,
            maybe_enable_token_auth_if_token_available,
        )
        from ray._raylet import GcsClient  # type: ignore[attr-defined]
        from ray.exceptions import AuthenticationError
    except ImportError:  # another Ray release: ray.init reports what it finds
        return
    try:
        with _quiet_stderr():
            if address == "auto":  # as ray.init does for a cluster found on this machine
                maybe_enable_token_auth_if_token_available(warn_if_disabled=False)
            ensure_token_if_auth_enabled(None, create_token_if_missing=False)
            GcsClient(gcs)
    except AuthenticationError as exc:
        raise RayUnavailable(auth_error_message(address, exc)) from None
    except Exception:  # noqa: BLE001 — not ours to word: ray.init reports it
        return


def _route_ray_messages() -> Callable[[], None] | None:
    """Ray's driver prints the messages the cluster publishes to it (a raylet that died, with
    the last 20 lines of its ``[state-dump]`` log; a worker killed for memory) to stdout from a
    thread of its own, through the terminal trl's display owns. Write them to a file in Ray's
    log folder of this node instead (``<session>/logs/trl-driver-<pid>.log``); trl says in one
    line of its own what became of each run. Returns the undo, or None where this Ray release
    prints differently."""
    try:
        import ray._private.worker as ray_worker

        original = ray_worker.print_to_stdstream
        node: Any = ray_worker._global_node
        logs = node.get_logs_dir_path()
    except Exception:  # noqa: BLE001 — another Ray release: its messages stay where it puts them
        return None
    path = os.path.join(logs, f"trl-driver-{os.getpid()}.log")

    def to_file(data: Mapping[str, Any], ignore_prefix: bool = False) -> None:
        with contextlib.suppress(OSError), open(path, "a", encoding="utf-8") as log:
            for line in data.get("lines", []):
                log.write(f"({data.get('pid', 'ray')}) {line}\n")

    ray_worker.print_to_stdstream = to_file

    def undo() -> None:
        ray_worker.print_to_stdstream = original

    return undo


class RayExecutor(Executor):
    """Runs on a Ray cluster (``address``) or on a local Ray instance (``address=None``)."""

    def __init__(self, address: str | None = None, num_cpus: int | None = None, poll_s: float = 0.05) -> None:
        self.address = address
        self.num_cpus = num_cpus
        """CPUs of a local instance (None: all of this machine's)."""
        self.poll_s = poll_s
        self.info: ClusterInfo | None = None
        """The cluster as ``connect`` found it."""
        self._started_here = False
        self._unroute: Callable[[], None] | None = None
        self._set_env: list[str] = []
        """Environment variables :meth:`connect` set for a local instance (undone by :meth:`close`)."""
        self._probed: set[str] = set()
        """Store URLs every node was found to reach (:func:`check_nodes_reach_store`)."""

    # ------------------------------------------------------------- connecting
    def connect(self, db_url: str) -> None:
        """Start or join Ray and check the store can serve it; idempotent."""
        ray = import_ray()
        if not ray.is_initialized():
            env = {k: os.environ[k] for k in FORWARDED_ENV if k in os.environ}
            # log_to_driver off: the workers' output and the raylets' [state-dump] lines stay in
            # Ray's log folder on each node (docs/cluster.md says where), not in the terminal.
            kwargs: dict[str, Any] = {"runtime_env": {"env_vars": env}, "log_to_driver": False,
                                      "include_dashboard": False, "configure_logging": False}
            if self.address is None and self.num_cpus is not None:
                kwargs["num_cpus"] = self.num_cpus
            if self.address is not None:
                probe_cluster(self.address)
            where = self.address or "a local instance"
            if self.address is None:
                self._give_local_workers_the_password(db_url)
            said = _Said()
            try:
                with _quiet_stderr() as said, _entrypoint_without_secrets(db_url):
                    # "local": always a new instance, never a cluster some other program left running.
                    ray.init(address=self.address or "local", **kwargs)
            except Exception as exc:
                if self.address is not None and (_is_auth_failure(exc) or "InvalidAuthToken" in said.text):
                    raise RayUnavailable(auth_error_message(self.address, exc)) from None
                if not isinstance(exc, (ConnectionError, RuntimeError, ValueError)):
                    raise
                why = f"{exc}; Ray said: {said.last_line()}" if said.last_line() else f"{exc}"
                raise RayUnavailable(f"--ray-address {where}: cannot start or reach Ray ({why})") from None
            self._started_here = True
            self._unroute = _route_ray_messages()
        self.info = cluster_info(ray)
        check_store_for_cluster(db_url, self.info)
        if db_url not in self._probed:
            check_nodes_reach_store(ray, db_url)
            self._probed.add(db_url)

    def _give_local_workers_the_password(self, db_url: str) -> None:
        """A local instance's workers are processes of this machine started by it: they
        inherit ``PGPASSWORD`` (libpq's) from this process, so that the password of a
        PostgreSQL ``db_url`` travels in no task argument here either. Undone by :meth:`close`."""
        from sqlalchemy.engine import make_url
        from sqlalchemy.exc import ArgumentError

        try:
            password = make_url(db_url).password
        except ArgumentError:
            return
        if password is None or "PGPASSWORD" in os.environ or make_url(db_url).get_backend_name() != "postgresql":
            return
        os.environ["PGPASSWORD"] = str(password)
        self._set_env.append("PGPASSWORD")

    def close(self) -> None:
        if self._started_here:
            import_ray().shutdown()
            self._started_here = False
        if self._unroute is not None:
            self._unroute()
            self._unroute = None
        for name in self._set_env:
            os.environ.pop(name, None)
        self._set_env.clear()

    @classmethod
    def describe_worker(cls, worker: str) -> str | None:
        """Whose Ray task ``worker`` is (:func:`ray_worker_name` made it), for `trl status`."""
        return describe_ray_worker(worker)

    # -------------------------------------------------------------- executing
    def execute(self, config: WorkerConfig, run_ids: Sequence[int] | None, emit: EmitFn) -> None:
        """A task for every queued run among ``run_ids`` (every queued run, and those queued
        meanwhile, when None) once its needs are done, until none is in flight; a task that
        died has its run requeued and submitted again (:class:`_Dispatch`). Ctrl-C, SIGTERM or
        a failure here cancels the tasks, marks their runs interrupted and is re-raised."""
        ray = import_ray()
        self.connect(config.db_url)
        info = self.info
        assert info is not None
        store = Store.open(config.db_url)
        tasks = _Dispatch(ray, store, config, run_ids, emit, info)
        stop: BaseException | None = None
        try:
            store.requeue_stale(config.lease_s, config.max_attempts)
            tasks.submit_queued()
            while tasks.inflight:
                ready, _ = ray.wait(list(tasks.inflight), num_returns=1, timeout=self.poll_s)
                tasks.drain()
                finished = tasks.collect(ready) | tasks.reclaim_stale()
                if run_ids is None and time.monotonic() - tasks.last_scan > RESCAN_S:
                    tasks.submit_queued()  # `trl worker`: runs queued meanwhile by other commands
                elif finished:
                    tasks.submit_queued(tasks.waiting | finished)  # a lost run again; runs that needed a finished one
        except BaseException as exc:  # re-raised as it came: SIGTERM's kind is kept
            stop = exc
            # Ctrl-C, SIGTERM, or a failure of this driver: no run it submitted stays `running`
            # until its lease runs out — each is marked interrupted, and the same command resumes it.
            why = ("interrupted by the user (Ctrl-C); the same command resumes it" if isinstance(exc, KeyboardInterrupt)
                   else f"interrupted: the driver failed ({type(exc).__name__}: {exc}); the same command resumes it")
            self._cancel(ray, store, tasks.inflight, tasks.drain, why)
        finally:
            with contextlib.suppress(Exception):  # the cluster may be gone; the store holds the truth
                tasks.drain()
            store.close()
        if stop is not None:
            raise stop

    def _cancel(self, ray: Any, store: Store, inflight: dict[Any, tuple[int, str]], drain: Any, why: str) -> None:
        """KeyboardInterrupt inside every task; wait for them to mark their runs interrupted."""
        for ref in inflight:
            with contextlib.suppress(Exception):  # a task whose node is gone
                ray.cancel(ref, force=False)
        deadline = time.monotonic() + CANCEL_GRACE_S
        pending = list(inflight)
        while pending and time.monotonic() < deadline:
            try:
                _, pending = ray.wait(pending, num_returns=len(pending), timeout=0.2)
                drain()
            except KeyboardInterrupt:
                continue
            except Exception:  # noqa: BLE001
                break
        # A task Ray could not reach (stuck in native code, node gone): close its run here.
        held = dict(inflight.values())
        for run in store.list_runs(list(held)):
            if run.status == RunStatus.RUNNING and run.worker == held[run.id]:
                store.finish(run.lease, RunStatus.INTERRUPTED, why)


class _Dispatch:
    """One :meth:`RayExecutor.execute`'s tasks: which are in flight, which queued runs wait on
    their needs, how many tasks each run has lost, and the actor their events come through."""

    def __init__(self, ray: Any, store: Store, config: WorkerConfig, run_ids: Sequence[int] | None,
                 emit: EmitFn, info: ClusterInfo) -> None:
        self.ray, self.store, self.config, self.run_ids, self.emit, self.info = ray, store, config, run_ids, emit, info
        self.task_config = replace(config, db_url=without_password(config.db_url))
        """What each task is given: the store URL without its password (each node has its own)."""
        self.events = _events_actor(ray)
        self.remote_run = ray.remote(max_retries=0)(_run_task)
        self.inflight: dict[Any, tuple[int, str]] = {}
        """Task → (run id, the worker name it claims the run under)."""
        self.tries: dict[int, int] = {}
        """Tasks lost per run: a run whose tasks keep dying is not resubmitted for ever."""
        self.driver = worker_name()
        """``host:pid`` of this driver: its tasks' worker names start with it, so `trl status`
        says whose tasks went silent when a driver is killed."""
        self.waiting: set[int] = set()
        """Queued runs without a task: their needs are not done yet."""
        self.last_scan = 0.0
        """When every run (``run_ids``) was last looked at (``time.monotonic()``)."""
        self.last_reclaim = time.monotonic()
        """When :meth:`reclaim_stale` last looked for runs silent past their lease."""
        self.store_ok_since: float | None = time.monotonic()
        """Since when the store has answered this driver without a break (None: it just did not)."""

    def submit(self, run: Any) -> None:
        """A task for ``run``, reserving what its family says it needs."""
        from tactile_rl.families import get_family
        from tactile_rl.families.base import run_resources
        from tactile_rl.specs import settings_from_json

        needs = run_resources(get_family(run.family), settings_from_json(run.family, run.settings))
        options = ray_options(needs)
        if options["num_cpus"] > self.info.max_node_cpus and self.info.max_node_cpus > 0:
            self.emit(WorkerLog(f"run {run.id}: needs {options['num_cpus']:g} CPUs but the largest node has "
                                f"{self.info.max_node_cpus:g}; Ray holds it until such a node joins"))
        worker = ray_worker_name(self.driver, run.id)
        ref = self.remote_run.options(**options, name=f"trl-{run.label}").remote(self.task_config, run.id, worker,
                                                                               self.events)
        self.inflight[ref] = (run.id, worker)

    def submit_queued(self, candidates: set[int] | None = None) -> None:
        """A task for every queued run (among ``candidates``; all of ``run_ids`` when None)
        that the store says is ready (``Store.ready_runs``: its needs done); the others wait."""
        if candidates is None:
            self.last_scan = time.monotonic()
        busy = {rid for rid, _ in self.inflight.values()}
        ids = self.run_ids if candidates is None else sorted(candidates)
        ready = {run.id: run for run in self.store.ready_runs(ids)}  # fails the runs that need a failed run
        for run in self.store.list_runs(ids):
            self.waiting.discard(run.id)
            if run.status != RunStatus.QUEUED or run.id in busy or self.tries.get(run.id, 0) > self.config.max_attempts:
                continue
            if run.id in ready:
                self.submit(run)
            else:
                self.waiting.add(run.id)

    def drain(self) -> None:
        """Hand on the events the actor holds."""
        ray = self.ray
        try:
            batch = ray.get(self.events.drain.remote(), timeout=DRAIN_TIMEOUT_S)
        except (ray.exceptions.ActorUnavailableError, ray.exceptions.GetTimeoutError):
            return  # unreachable for now (restarting, a network blip, a loaded node): asked again next time
        except ray.exceptions.RayActorError as exc:
            # Gone for good: a new one for the tasks submitted from now on. The tasks running
            # keep the old one, so their progress bars stop; the store records them as ever.
            self.emit(WorkerLog(f"progress events lost ({type(exc).__name__}); runs go on, "
                                "the summary reads the store"))
            self.events = _events_actor(ray)
            return
        for event in batch:
            self.emit(event)

    def collect(self, ready: Sequence[Any]) -> set[int]:
        """The runs of the tasks in ``ready``, which ended; a task that died (its worker or node)
        has its run requeued at once (``requeue_dead_worker``) and counted against it."""
        finished: set[int] = set()
        for ref in ready:
            run_id, worker = self.inflight.pop(ref)
            finished.add(run_id)
            try:
                said = self.ray.get(ref)
            except self.ray.exceptions.RayError as exc:  # the task's worker or node died
                self.tries[run_id] = self.tries.get(run_id, 0) + 1
                reason = f"Ray task of worker {worker} died ({type(exc).__name__})"
                requeue_dead_worker(self.store, worker, reason, self.config.max_attempts, self.emit)
                continue
            if isinstance(said, str) and said.startswith(NO_STORE):  # its node cannot open the store
                self.emit(WorkerLog(f"run {run_id}: {said.removeprefix(NO_STORE)}; the run stays queued"))
        return finished


    def reclaim_stale(self) -> set[int]:
        """Every heartbeat period: runs silent past their lease requeued (or failed past
        ``max_attempts``) as ``Store.requeue_stale`` does, and the tasks in flight that held
        them given up (force-cancelled where Ray can still reach them; one that comes back is
        fenced). Returns those tasks' runs, to submit again. While the store does not answer,
        nothing is taken: the lease is judged only once the store has answered this driver for
        half a lease, so that every live task has beaten since an outage of the store itself."""
        from sqlalchemy.exc import InterfaceError, OperationalError

        now = time.monotonic()
        if now - self.last_reclaim < self.config.heartbeat_s or not self.inflight:
            return set()
        self.last_reclaim = now
        held = {run_id: (ref, worker) for ref, (run_id, worker) in self.inflight.items()}
        try:
            runs = self.store.list_runs(sorted(held))
            if self.store_ok_since is None:
                self.store_ok_since = now
            if now - self.store_ok_since < self.config.lease_s / 2:
                return set()
            _, failed = self.store.requeue_stale(self.config.lease_s, self.config.max_attempts)
            runs = self.store.list_runs(sorted(held))
            # A queued run's task may not have started (no free CPU yet): taken from it only
            # when it had claimed the run (an attempt under its name).
            claimed = {run.id for run in runs if run.status == RunStatus.QUEUED and
                       any(a.worker == held[run.id][1] for a in self.store.attempts_of(run.id))}
        except (OperationalError, InterfaceError):  # the store is away: asked again next period
            self.store_ok_since = None
            return set()
        taken: set[int] = set()
        for run in runs:
            ref, worker = held[run.id]
            if run.status == RunStatus.QUEUED:
                if run.id not in claimed:
                    continue  # its task waits for a CPU
            elif run.status == RunStatus.RUNNING:
                if run.worker == worker:
                    continue  # still its task's
            elif run.id not in failed:
                continue  # ended by its task: ray.wait returns it
            del self.inflight[ref]
            with contextlib.suppress(Exception):  # its node unreachable or gone
                self.ray.cancel(ref, force=True)
            self.tries[run.id] = self.tries.get(run.id, 0) + 1
            fate = "failed after its attempts" if run.id in failed else "requeued"
            self.emit(WorkerLog(f"run {run.id}: its task (worker {worker}) was silent past the "
                                f"{self.config.lease_s:g} s lease; {fate}"))
            taken.add(run.id)
        return taken


def ray_worker_name(driver: str, run_id: int) -> str:
    """The worker name a task claims its run under: ``<driver host:pid>/ray-<run>-<nonce>``."""
    return f"{driver}/ray-{run_id}-{uuid.uuid4().hex[:8]}"


def ray_task_driver(worker: str) -> str | None:
    """The driver (``host:pid``) of a worker name :func:`ray_worker_name` made; None for other names."""
    driver, sep, task = worker.rpartition("/")
    return driver if sep and task.startswith("ray-") else None


def describe_ray_worker(worker: str) -> str | None:
    """For `trl status` (:meth:`RayExecutor.describe_worker`): whose Ray task a worker name is,
    and whether that driver still runs (known when it ran on this machine). None for a worker
    that is not a Ray task."""
    driver = ray_task_driver(worker)
    if driver is None:
        return None
    host, _, pid = driver.rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return f"a Ray task of the trl driver {driver}"
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return f"a Ray task of the trl driver {driver}, which is gone: its tasks went with it"
    except PermissionError:
        pass  # another user's process: it exists
    return f"a Ray task of the trl driver {driver}, which still runs"


def _events_actor(ray: Any) -> Any:
    """The events actor, on this driver's own node: a worker node's death cannot take it along."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    here = NodeAffinitySchedulingStrategy(node_id=ray.get_runtime_context().get_node_id(), soft=False)
    return ray.remote(num_cpus=0)(_Events).options(scheduling_strategy=here).remote()


class _Events:
    """An actor holding the tasks' progress events until the driver drains them."""

    def __init__(self) -> None:
        self._events: list[Event] = []

    def put(self, event: Event) -> None:
        self._events.append(event)

    def drain(self) -> list[Event]:
        out, self._events = self._events, []
        return out


_STORES: dict[str, Store] = {}
"""Open stores of this Ray worker process: Ray reuses the process for the job's next task."""


def _worker_store(url: str) -> Store:
    if url not in _STORES:
        _STORES[url] = Store.open(url)
    return _STORES[url]


def _run_task(config: WorkerConfig, run_id: int, worker: str, events: Any) -> str:
    """One run inside a Ray worker; returns ``"ran"``, ``"skipped"`` or ``"interrupted"``."""
    import ray

    node = ray.get_runtime_context().get_node_id()[:12]
    scratch = config.scratch_root or os.environ.get("TRL_SCRATCH")
    if scratch and "{node}" in scratch:
        config = replace(config, scratch_root=scratch.replace("{node}", node))

    def emit(event: Event) -> None:
        events.put.remote(event)  # fire and forget: ordered per caller, no round trip

    try:
        store = _worker_store(config.db_url)
    except StoreError as exc:  # this node has no password for it (or cannot reach it)
        return f"{NO_STORE}the Ray node {ray.util.get_node_ip_address()} cannot open the store: {exc}; {STORE_HELP}"
    try:
        ran = work_loop(config, emit, [run_id], worker=worker, store=store)
    except KeyboardInterrupt:
        return "interrupted"
    return "ran" if ran else "skipped"


NO_STORE = "no store: "
"""How a task's result starts when its node could not open the store."""


def _probe_store(url: str) -> str | None:
    """On one node: None where it can connect to the store at ``url`` (given without its
    password: libpq finds it on the node), else the one-line reason."""
    from tactile_rl.store.engine import create_store_engine

    try:
        engine = create_store_engine(url)
        try:
            with engine.connect():
                pass
        finally:
            engine.dispose()
    except StoreError as exc:
        return str(exc)
    except Exception as exc:  # noqa: BLE001 — any reason is said, in one line
        reason = str(getattr(exc, "orig", None) or exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return f"--db {display_url(url)}: cannot open the store ({scrub(reason, url)})"
    return None


def check_nodes_reach_store(ray: Any, db_url: str) -> None:
    """Before anything is queued: every alive node that runs runs (CPUs > 0) opens a connection
    to the store as its tasks will — with the URL without its password — and a node that
    cannot is a one-line :class:`RayUnavailable` naming it and why. A SQLite store (one
    machine's file) is not probed. A node that does not answer within
    :data:`STORE_PROBE_TIMEOUT_S` (busy, or gone) is left to its runs."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        if make_url(db_url).get_backend_name() == "sqlite":
            return
    except ArgumentError:
        return
    url = without_password(db_url)
    nodes = [n for n in ray.nodes() if n.get("Alive") and float(n.get("Resources", {}).get("CPU", 0)) > 0]
    probe = ray.remote(num_cpus=0, max_retries=0)(_probe_store)
    refs = {probe.options(scheduling_strategy=NodeAffinitySchedulingStrategy(node_id=n["NodeID"], soft=False),
                          name="trl-store-probe").remote(url): n for n in nodes}
    ready, _ = ray.wait(list(refs), num_returns=len(refs), timeout=STORE_PROBE_TIMEOUT_S)
    for ref in ready:
        try:
            said = ray.get(ref)
        except ray.exceptions.RayError:
            continue  # the node went while answering: its runs say what became of them
        if said:
            where = refs[ref].get("NodeManagerAddress", "?")
            raise RayUnavailable(f"the Ray node {where} cannot open the store: {said}; {STORE_HELP}")


@contextlib.contextmanager
def _entrypoint_without_secrets(db_url: str) -> Iterator[None]:
    """While ``ray.init`` registers the job: the entrypoint Ray records for it (this process's
    command line, kept in the cluster's job table and shown by ``ray list jobs`` and the
    dashboard) with ``db_url``'s secrets masked — a ``--db`` given on the command line holds them."""
    try:
        import ray._private.utils as ray_utils

        original = ray_utils.get_entrypoint_name
    except (ImportError, AttributeError):  # another Ray release
        yield
        return

    def masked() -> str:
        return scrub(original(), db_url)

    ray_utils.get_entrypoint_name = masked
    try:
        yield
    finally:
        ray_utils.get_entrypoint_name = original
