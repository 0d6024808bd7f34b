"""No secret in what Ray holds (issue 31, part 4), on the cluster of namespaced hosts.

The store's password is a sentinel the PostgreSQL host checks (``scram-sha-256``). The driver
on the head host is given it in ``--db`` on its command line — the worst case: Ray records
a driver's command line as its job's entrypoint — and each worker host has it in its own
``~/.pgpass`` (docs/cluster.md, step 1). After a job, everything Ray holds that can be read is
searched for it in every encoding a file or a URL could hold it in: the cluster's state as
the state API serves it (tests/cluster/ray_scan.py, from the GCS) and every file under each
node's Ray folder (its session's logs included).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from urllib.parse import quote, quote_plus

from tactile_rl.cluster.rehearsal import Cluster
from tactile_rl.store import RunStatus, Store
from tests.conftest import SYNTHETIC_REGISTRY
from tests.netns import SENTINEL

SCAN = Path(__file__).with_name("ray_scan.py")


def forms(secret: str) -> list[str]:
    return sorted({secret, quote(secret, safe=""), quote_plus(secret)})


def _files_with(roots: list[Path], needles: list[str]) -> tuple[list[str], int]:
    """The files under ``roots`` holding a needle (UTF-8 or UTF-16), and how many were read."""
    encoded = [n.encode(enc) for n in needles for enc in ("utf-8", "utf-16-le", "utf-16-be")]
    hits, read = [], 0
    for root in roots:
        for path in root.rglob("*"):
            if path.is_symlink() or not path.is_file():
                continue
            try:
                data = path.read_bytes()
            except OSError:
                continue
            read += 1
            if any(e in data for e in encoded):
                hits.append(str(path))
    return hits, read


def _scan(cluster: Cluster, needles: list[str], *markers: str) -> dict[str, list[str]]:
    result = subprocess.run(cluster.head.command(sys.executable, str(SCAN), cluster.ray_address, *markers),
                            input="\n".join(needles), env=cluster.env(cluster.head, "driver-home"),
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    said = json.loads(result.stdout.strip().splitlines()[-1])
    assert said["bytes"]["jobs"] and said["bytes"]["task events"]  # it read them
    return dict(said["found"])


def _study(cluster: Cluster, name: str) -> tuple[Path, dict[str, str]]:
    work = cluster.root / name
    work.mkdir()
    (work / "experiments.toml").write_text(SYNTHETIC_REGISTRY)
    env = cluster.driver_env(TRL_FAMILY_MODULES="synthetic=tactile_rl.runner.synthetic",
                             TRL_EXPERIMENTS=str(work / "experiments.toml"))
    del env["TRL_DB"]  # on the command line instead
    return work, env


def test_a_job_on_the_cluster_leaves_the_store_password_nowhere_ray_can_be_read(cluster: Cluster) -> None:
    database = cluster.new_database("secrets")
    work, env = _study(cluster, "secrets")
    proc = cluster.trl("--db", cluster.db_url(database=database), "run", "S1", "--budget", "tiny", "--seeds", "2",
                       *cluster.ray_address_arg(), env=env, cwd=work, stdout=subprocess.PIPE,
                       stderr=subprocess.STDOUT)
    out = proc.communicate(timeout=600)[0]
    assert proc.returncode == 0, out
    store = Store.open(cluster.local_db_url(database))
    runs = store.list_runs()
    assert len(runs) == 2 and all(r.status == RunStatus.DONE for r in runs)
    store.close()
    # The runs ran on the worker hosts (the head has no CPU for them), which found the
    # password in their own ~/.pgpass.
    assert any((cluster.root / h.name / "ray").rglob("worker-*.out") for h in cluster.workers)
    needles = forms(SENTINEL)
    assert not any(n in out for n in needles)
    found = _scan(cluster, needles)
    assert found == {part: [] for part in found}, found
    roots = [cluster.root / h.name / "ray" for h in [cluster.head, *cluster.workers]]
    roots += [cluster.root / cluster.head.name / "driver-home"]
    hits, read = _files_with(roots, needles)
    assert not hits and read > 50, (hits, read)
    # The scan is not blind: what a driver puts on its command line is found in the job table,
    # and the password where it is meant to be, in a worker host's ~/.pgpass.
    marker = "trl-control-marker-1f3a"
    assert "jobs" in [part for part, hit in _scan(cluster, [], marker).items() if marker in hit]
    assert _files_with([cluster.root / cluster.workers[0].name / "home"], needles)[0]


def test_a_worker_host_without_the_password_is_named_before_anything_is_queued(cluster: Cluster) -> None:
    database = cluster.new_database("nopass")
    work, env = _study(cluster, "nopass")
    pgpass = cluster.root / cluster.workers[1].name / "home" / ".pgpass"
    line = pgpass.read_text()
    pgpass.unlink()
    try:
        result = subprocess.run(cluster.head.command(sys.executable, "-m", "tactile_rl.cli", "--db",
                                                     cluster.db_url(database=database), "run", "S1", "--budget",
                                                     "tiny", "--seeds", "1", *cluster.ray_address_arg()),
                                env=env, cwd=work, capture_output=True, text=True, timeout=600)
    finally:
        pgpass.write_text(line)
        pgpass.chmod(0o600)
    assert result.returncode == 2, result.stdout + result.stderr
    assert result.stderr.startswith(f"error: the Ray node {cluster.workers[1].address} cannot open the store: --db "
                                    f"postgresql+psycopg://trl@{cluster.db.address}:5432/{database}: cannot open the "
                                    "store ("), result.stderr
    assert "no password supplied" in result.stderr and "~/.pgpass" in result.stderr
    assert result.stderr.count("\n") == 1 and SENTINEL not in result.stderr + result.stdout
    store = Store.open(cluster.local_db_url(database), create=False)
    assert not store.has_schema or store.list_runs() == []  # nothing queued
    store.close()
