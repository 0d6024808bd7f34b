"""The Ray executor: each queued run becomes one Ray task that runs the same ``work_loop``.

- Without an address a local Ray instance starts in this process (and stops with it);
  with one (``--ray-address auto`` or ``ray://head:10001`` …) the runs go to that cluster.
- Each task asks for the resources its run needs (``Family.resources``), so Ray packs
  runs onto nodes; the task claims exactly its run, under a worker name the driver chose.
- Progress events travel back through one small actor the driver drains.
- A task that dies with its worker or node has its run requeued at once (the driver
  knows the task is gone) and resubmitted; the new attempt resumes from the run's last
  checkpoint, which the run storage makes reachable from any node.
- Ctrl-C (or SIGTERM) cancels the tasks: Ray raises KeyboardInterrupt inside them, the
  worker marks its run interrupted, exactly as in the local pool.
"""

from __future__ import annotations

import os
import socket
import time
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

from tactile_rl.runner.events import EmitFn, Event, WorkerLog
from tactile_rl.runner.executor import Executor, requeue_dead_worker
from tactile_rl.runner.worker import WorkerConfig, work_loop
from tactile_rl.store import RunStatus, Store

RESCAN_S = 5.0
"""How often ``trl worker --executor ray`` looks for runs queued after it started."""

CANCEL_GRACE_S = 30.0
"""How long a cancelled task may take to mark its run interrupted."""

FORWARDED_ENV = ("TRL_FAMILY_MODULES", "TRL_SCRATCH", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                 "OPENBLAS_NUM_THREADS")
"""Environment variables of the driver that Ray workers on every node must see."""


class RayUnavailable(RuntimeError):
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

    # ------------------------------------------------------------- connecting
    def connect(self, db_url: str) -> None:
        """Start or join Ray and check the store can serve it; idempotent."""
        ray = import_ray()
        if not ray.is_initialized():
            env = {k: os.environ[k] for k in FORWARDED_ENV if k in os.environ}
            kwargs: dict[str, Any] = {"runtime_env": {"env_vars": env}, "log_to_driver": True,
                                      "include_dashboard": False, "configure_logging": False}
            if self.address is None and self.num_cpus is not None:
                kwargs["num_cpus"] = self.num_cpus
            try:
                # "local": always a new instance, never a cluster some other program left running.
                ray.init(address=self.address or "local", **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = self.address or "a local instance"
                raise RayUnavailable(f"--ray-address {where}: cannot start or reach Ray ({exc})") from None
            self._started_here = True
        self.info = cluster_info(ray)
        check_store_for_cluster(db_url, self.info)

    def close(self) -> None:
        if self._started_here:
            import_ray().shutdown()
            self._started_here = False

    # -------------------------------------------------------------- executing
    def execute(self, config: WorkerConfig, run_ids: Sequence[int] | None, emit: EmitFn) -> None:
        ray = import_ray()
        self.connect(config.db_url)
        info = self.info
        assert info is not None
        store = Store.open(config.db_url)
        events = ray.remote(num_cpus=0)(_Events).remote()
        remote_run = ray.remote(max_retries=0)(_run_task)
        inflight: dict[Any, tuple[int, str]] = {}
        tries: dict[int, int] = {}
        """Tasks lost per run: a run whose tasks keep dying is not resubmitted for ever."""
        driver = socket.gethostname()

        def submit(run: Any) -> None:
            from tactile_rl.families import get_family
            from tactile_rl.families.base import run_resources
            from tactile_rl.specs import settings_from_json

            needs = run_resources(get_family(run.family), settings_from_json(run.family, run.settings))
            options = ray_options(needs)
            if options["num_cpus"] > info.max_node_cpus and info.max_node_cpus > 0:
                emit(WorkerLog(f"run {run.id}: needs {options['num_cpus']:g} CPUs but the largest node has "
                               f"{info.max_node_cpus:g}; Ray holds it until such a node joins"))
            worker = f"{driver}:ray-{run.id}-{uuid.uuid4().hex[:8]}"
            ref = remote_run.options(**options, name=f"trl-{run.label}").remote(config, run.id, worker, events)
            inflight[ref] = (run.id, worker)

        waiting: set[int] = set()
        """Queued runs without a task: their needs are not done yet."""
        last_scan = 0.0

        def submit_queued(candidates: set[int] | None = None) -> None:
            """A task for every queued run (among ``candidates``; all of ``run_ids`` when None)
            whose needs are done; the others wait for them."""
            nonlocal last_scan
            store.fail_blocked()
            if candidates is None:
                last_scan = time.monotonic()
            busy = {rid for rid, _ in inflight.values()}
            ids = run_ids if candidates is None else sorted(candidates)
            for run in store.list_runs(ids):
                waiting.discard(run.id)
                if run.status != RunStatus.QUEUED or run.id in busy or tries.get(run.id, 0) > config.max_attempts:
                    continue
                if all(d.status == RunStatus.DONE for d in store.needs_of(run.id)):
                    submit(run)
                else:
                    waiting.add(run.id)

        def drain() -> None:
            for event in ray.get(events.drain.remote()):
                emit(event)

        interrupted: KeyboardInterrupt | None = None
        try:
            store.requeue_stale(config.lease_s, config.max_attempts)
            submit_queued()
            while inflight:
                ready, _ = ray.wait(list(inflight), num_returns=1, timeout=self.poll_s)
                drain()
                finished: set[int] = set()
                for ref in ready:
                    run_id, worker = inflight.pop(ref)
                    finished.add(run_id)
                    try:
                        ray.get(ref)
                    except ray.exceptions.RayError as exc:  # the task's worker or node died
                        tries[run_id] = tries.get(run_id, 0) + 1
                        reason = f"Ray task of worker {worker} died ({type(exc).__name__})"
                        requeue_dead_worker(store, worker, reason, config.max_attempts, emit)
                if run_ids is None and time.monotonic() - last_scan > RESCAN_S:
                    submit_queued()  # `trl worker`: runs queued meanwhile by other commands
                elif finished:
                    submit_queued(waiting | finished)  # a lost run again; runs that needed a finished one
        except KeyboardInterrupt as exc:  # re-raised as it came: SIGTERM's kind is kept
            interrupted = exc
            self._cancel(ray, store, inflight, drain)
        finally:
            try:
                drain()
            except Exception:  # noqa: BLE001 — the cluster may be gone; the store holds the truth
                pass
            store.close()
        if interrupted is not None:
            raise interrupted

    def _cancel(self, ray: Any, store: Store, inflight: dict[Any, tuple[int, str]], drain: Any) -> None:
        """Ctrl-C: KeyboardInterrupt inside every task; wait for them to mark their runs."""
        for ref in inflight:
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
                store.finish(run.lease, RunStatus.INTERRUPTED,
                             "interrupted by the user (Ctrl-C); the same command resumes it")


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
        ran = work_loop(config, emit, [run_id], worker=worker, store=_worker_store(config.db_url))
    except KeyboardInterrupt:
        return "interrupted"
    return "ran" if ran else "skipped"
