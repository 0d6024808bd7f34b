"""No secret in Ray task arguments (issue 31, part 4), without a cluster: what the driver hands
Ray for each task, pickled as Ray pickles it, holds no store password; the job's entrypoint
Ray records is masked. (tests/cluster/test_secrets_on_cluster.py runs a real job on a cluster
of namespaced hosts and scans everything Ray holds.)"""

from __future__ import annotations

from pathlib import Path
from typing import Any
from urllib.parse import quote, quote_plus

import pytest

from tactile_rl.runner import ray_cluster
from tactile_rl.runner.ray_cluster import ClusterInfo, _entrypoint_without_secrets
from tactile_rl.runner.ray_executor import _Dispatch
from tactile_rl.runner.worker import WorkerConfig
from tactile_rl.specs import load_registry
from tactile_rl.store import Store
from tactile_rl.store.engine import without_password

SENTINEL = "S3ntinel-ray-pw"


def forms(secret: str) -> list[bytes]:
    return [f.encode() for f in {secret, quote(secret, safe=""), quote_plus(secret)}]


class _Remote:
    """A Ray remote function or actor class, recording what it is called with."""

    def __init__(self, calls: list[tuple[Any, ...]]) -> None:
        self.calls = calls

    def options(self, **_: Any) -> _Remote:
        return self

    def remote(self, *args: Any) -> object:
        self.calls.append(args)
        return object()


class _FakeRay:
    """What ``_Dispatch`` uses of Ray: remote functions and actors, and this node's id."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []

    def remote(self, *_: Any, **__: Any) -> Any:
        return lambda fn: _Remote(self.calls)

    def get_runtime_context(self) -> Any:
        class Context:
            def get_node_id(self) -> str:
                return "ab" * 28

        return Context()


@pytest.mark.parametrize("url", [
    f"postgresql+psycopg://trl:{SENTINEL}@db.internal:5432/trl",
    f"postgresql+psycopg://trl:{quote(SENTINEL + '@/:', safe='')}@db.internal/trl",
    f"postgresql+psycopg://trl@db.internal/trl?password={SENTINEL}&sslmode=require",
])
def test_the_tasks_get_the_store_url_without_its_password(url: str, synthetic: Path, tmp_path: Path) -> None:
    import ray.cloudpickle as cloudpickle

    store = Store.open(f"sqlite:///{tmp_path / 'results.db'}")  # the driver's own store: any
    ids = store.enqueue(load_registry(synthetic).expand(["S1"], [0, 1], "tiny")).queued
    fake = _FakeRay()
    config = WorkerConfig(db_url=url, runs_root=str(tmp_path / "runs"))
    tasks = _Dispatch(fake, store, config, ids, lambda e: None, ClusterInfo(2, 2, 1.0, 2.0))
    tasks.submit_queued()
    submitted = [args for args in fake.calls if args and isinstance(args[0], WorkerConfig)]
    assert len(submitted) == 2
    for args in submitted:
        assert args[0].db_url == without_password(url) and "@db.internal" in args[0].db_url
        pickled = cloudpickle.dumps(args)  # the bytes Ray keeps of the task's arguments
        assert not any(f in pickled for f in forms(SENTINEL) if len(f) > 3), args
    store.close()


def test_the_entrypoint_ray_records_names_no_password(monkeypatch: pytest.MonkeyPatch) -> None:
    import ray._private.utils as ray_utils

    url = f"postgresql+psycopg://trl:{SENTINEL}@db/trl"
    monkeypatch.setattr(ray_utils, "get_entrypoint_name", lambda: f"/venv/bin/trl --db {url} run tactile")
    with _entrypoint_without_secrets(url):
        assert ray_utils.get_entrypoint_name() == "/venv/bin/trl --db postgresql+psycopg://trl:***@db/trl run tactile"
    assert SENTINEL in ray_utils.get_entrypoint_name()  # put back as it was


def test_a_node_that_cannot_open_the_store_is_one_line_naming_it(monkeypatch: pytest.MonkeyPatch) -> None:
    """What ``check_nodes_reach_store`` makes of a node's refusal (the probe itself runs on
    the cluster tests' nodes)."""

    class Ref:
        pass

    ref = Ref()

    class Ray:
        exceptions = type("E", (), {"RayError": RuntimeError})

        def nodes(self) -> list[dict[str, Any]]:
            return [{"Alive": True, "NodeID": "ab" * 28, "NodeManagerAddress": "198.18.0.3",
                     "Resources": {"CPU": 1.0}},
                    {"Alive": True, "NodeID": "cd" * 28, "NodeManagerAddress": "198.18.0.2", "Resources": {"CPU": 0.0}}]

        def remote(self, **_: Any) -> Any:
            class Probe:
                def options(self, **__: Any) -> Probe:
                    return self

                def remote(self, url: str) -> Ref:
                    assert SENTINEL not in url
                    return ref

            return lambda fn: Probe()

        def wait(self, refs: list[Ref], num_returns: int, timeout: float) -> tuple[list[Ref], list[Ref]]:
            assert refs == [ref]  # the head with 0 CPUs runs no runs: not asked
            return refs, []

        def get(self, _: Ref) -> str:
            return "--db postgresql+psycopg://trl@db/trl: cannot open the store (connection failed: fe_sendauth: no password supplied)"

    with pytest.raises(ray_cluster.RayUnavailable) as caught:
        ray_cluster.check_nodes_reach_store(Ray(), f"postgresql+psycopg://trl:{SENTINEL}@db/trl")
    said = str(caught.value)
    assert said.startswith("the Ray node 198.18.0.3 cannot open the store: --db postgresql+psycopg://trl@db/trl: cannot "
                           "open the store (connection failed: fe_sendauth: no password supplied); give every node")
    assert "~/.pgpass" in said and "docs/cluster.md, step 1" in said and "\n" not in said
