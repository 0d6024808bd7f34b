"""A Ray cluster as the driver finds it, before any run is handed out: probing, auth, the store.

- Without an address a local Ray instance starts in this process (and stops with it);
  with one (``--ray-address auto`` or ``ray://head:10001`` …) the driver joins that cluster
  (:func:`start_or_join`).
- Before joining a cluster the driver probes its address: nothing listening, or a token the
  cluster refuses, is a one-line error in seconds instead of Ray's minutes of GCS warnings
  (:func:`probe_cluster`, :func:`auth_error_message`).
  Ray's own log lines (the workers' output, the raylets' ``[state-dump]``) stay in Ray's log
  folder on each node (``log_to_driver`` off), and what the cluster publishes to drivers (a
  raylet that died, with its log's last lines) goes to ``trl-driver-<pid>.log`` there; trl's
  progress display and its one line per lost task are all the terminal shows.
- No secret in what Ray holds: tasks get the store URL without its password
  (``store.engine.without_password``); each node's worker connects with libpq's own password
  sources on that node (``~/.pgpass``, ``PGPASSFILE``, ``PGPASSWORD``), which the driver checks
  on every node before anything is queued (:func:`check_nodes_reach_store`). The driver's
  command line, which Ray records as the job's entrypoint, is recorded with the store's
  secrets masked. A SQLite store is refused for a cluster of more than one node
  (:func:`check_store_for_cluster`).

Handing runs out to the cluster is :mod:`tactile_rl.runner.ray_executor`'s.
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import sys
import tempfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from tactile_rl.errors import TrlError
from tactile_rl.store import StoreError, display_url
from tactile_rl.store.engine import without_password
from tactile_rl.store.urls import scrub

PROBE_TIMEOUT_S = 5.0
"""How long the driver waits for a TCP answer from the cluster's address."""

AUTH_HELP = ("run trl with RAY_AUTH_MODE=token and the head's token: RAY_AUTH_TOKEN_PATH=<a copy of the "
             "head's ~/.ray/auth_token> or RAY_AUTH_TOKEN=<its contents> (see docs/cluster.md, step 4)")


STORE_PROBE_TIMEOUT_S = 120.0
"""How long the driver waits for every node to say whether it can open the store; a node
that has not answered by then is left to its runs to report."""

STORE_HELP = ("give every node the store's password through libpq on that node: a ~/.pgpass line "
              "(host:port:database:user:password, mode 0600) for the user running `ray start`, or "
              "PGPASSFILE=<such a file> in its environment (see docs/cluster.md, step 1)")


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


def start_or_join(ray: Any, address: str | None, num_cpus: int | None, db_url: str,
                  env: Mapping[str, str]) -> Callable[[], None] | None:
    """``ray.init``: a new local instance (``address`` None, of ``num_cpus`` CPUs, None: all of
    this machine's) or the cluster at ``address``, probed first (:func:`probe_cluster`); its
    workers see ``env``. What Ray writes while it connects stays off the terminal, the job's
    entrypoint is recorded without ``db_url``'s secrets, and a refusal is one
    :class:`RayUnavailable` line (a token the cluster refuses: :func:`auth_error_message`).
    Returns the undo of where Ray's published messages now go (:func:`_route_ray_messages`)."""
    # log_to_driver off: the workers' output and the raylets' [state-dump] lines stay in
    # Ray's log folder on each node (docs/cluster.md says where), not in the terminal.
    kwargs: dict[str, Any] = {"runtime_env": {"env_vars": dict(env)}, "log_to_driver": False,
                              "include_dashboard": False, "configure_logging": False}
    if address is None and num_cpus is not None:
        kwargs["num_cpus"] = num_cpus
    if address is not None:
        probe_cluster(address)
    where = address or "a local instance"
    said = _Said()
    try:
        with _quiet_stderr() as said, _entrypoint_without_secrets(db_url):
            # "local": always a new instance, never a cluster some other program left running.
            ray.init(address=address or "local", **kwargs)
    except Exception as exc:
        if address is not None and (_is_auth_failure(exc) or "InvalidAuthToken" in said.text):
            raise RayUnavailable(auth_error_message(address, exc)) from None
        if not isinstance(exc, (ConnectionError, RuntimeError, ValueError)):
            raise
        why = f"{exc}; Ray said: {said.last_line()}" if said.last_line() else f"{exc}"
        raise RayUnavailable(f"--ray-address {where}: cannot start or reach Ray ({why})") from None
    return _route_ray_messages()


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
