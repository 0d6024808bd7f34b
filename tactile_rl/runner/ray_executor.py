"""The Ray executor: each queued run becomes one Ray task that runs the same ``work_loop``.

- The driver starts or joins Ray and checks the cluster can serve the store before anything
  is queued: :mod:`tactile_rl.runner.ray_cluster` (probing, auth, the store on every node).
- Each task asks for the resources its run needs (``Family.resources``), so Ray packs
  runs onto nodes; the task claims exactly its run, under a worker name the driver chose
  (:func:`ray_worker_name`, parsed back by :meth:`RayExecutor.describe_worker`). A run is
  handed out once the store says it is ready (``Store.ready_runs``).
- Progress events travel back through one small actor the driver drains, placed on the
  driver's own node (the driver dies with that node anyway), so that no worker node's death
  takes it along; one that is lost all the same is rebuilt.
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
- No secret in a task's arguments: tasks get the store URL without its password; a local
  instance (no address) is this machine: its workers are given the password in their
  environment (``PGPASSWORD``), never in an argument.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

from tactile_rl.runner.events import EmitFn, Event, WorkerLog
from tactile_rl.runner.executor import Executor, requeue_dead_worker
from tactile_rl.runner.ray_cluster import (
    STORE_HELP,
    ClusterInfo,
    check_nodes_reach_store,
    check_store_for_cluster,
    cluster_info,
    import_ray,
    start_or_join,
)
from tactile_rl.runner.worker import THREAD_VARS, WorkerConfig, work_loop
from tactile_rl.store import RunStatus, Store, StoreError, worker_name
from tactile_rl.store.engine import without_password

RESCAN_S = 5.0
"""How often ``trl worker --executor ray`` looks for runs queued after it started."""

CANCEL_GRACE_S = 30.0
"""How long a cancelled task may take to mark its run interrupted."""

DRAIN_TIMEOUT_S = 30.0
"""How long one drain of the events actor may wait; a slower one is asked again next time."""

FORWARDED_ENV = ("TRL_FAMILY_MODULES", "TRL_SCRATCH", *THREAD_VARS)
"""Environment variables of the driver that Ray workers on every node must see."""


def ray_options(resources: Mapping[str, float]) -> dict[str, Any]:
    """A family's ``{"CPU": 19, "GPU": 0, …}`` as Ray task options."""
    rest = {k: float(v) for k, v in resources.items() if k not in ("CPU", "GPU") and v}
    options: dict[str, Any] = {"num_cpus": float(resources.get("CPU", 1.0)),
                               "num_gpus": float(resources.get("GPU", 0.0))}
    if rest:
        options["resources"] = rest
    return options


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
            if self.address is None:
                self._give_local_workers_the_password(db_url)
            self._unroute = start_or_join(ray, self.address, self.num_cpus, db_url, env)
            self._started_here = True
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
