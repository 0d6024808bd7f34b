"""The faults of a real cluster, on the cluster of namespaced hosts (issue 31, part 2).

Each test runs two runs of a gated synthetic experiment through ``trl run … --executor ray``
on the head host: the runs wait before step 20, their checkpoint at step 20 recorded, until
the test creates a file (every host sees the machine's disk), so each fault lands while they
run, however loaded the machine. Then the fault, the gate opened, and the checks: the
command's exit code, every run ``done``, each run's metric rows exactly those of the same
run undisturbed (every (step, key) once, the same values), and the attempts. Each test
prints one line, ``fault: … recovered in … s, attempts …``, the figures of docs/results.md.

The last test runs a small real study the same way (contour at ``small``, a tactile and a
curricula run at ``tiny``), through a PostgreSQL outage from its first metric row on.

The store is read through the PostgreSQL server's Unix socket (``Cluster.local_db_url``),
which no cut link touches.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from tactile_rl.cluster.rehearsal import Cluster
from tactile_rl.runner.executor import InlineExecutor
from tactile_rl.runner.worker import WorkerConfig
from tactile_rl.specs import load_registry
from tactile_rl.store import RunInfo, RunStatus, Store
from tactile_rl.store.models import utcnow
from tests.conftest import SYNTHETIC_REGISTRY, silence

GATE_STEP, STEPS = 20, 40
CEILING_S = 420.0
"""A bound on a broken run, never a wait anything relies on."""


def _registry(gate: Path) -> str:
    return SYNTHETIC_REGISTRY + f"""
[[experiments]]
id = "G"
family = "synthetic"
tasks = ["work"]
settings = {{ steps = {STEPS}, work = 20, checkpoint_every = 10, wait_at_step = {GATE_STEP}, wait_for = "{gate}" }}
"""


def _rows(store: Store, run_id: int) -> list[tuple[int, str, float | None]]:
    """The run's rows as (step, key, value), checking none is there twice; a resumed attempt's
    own ``resumed_from`` row left out (an undisturbed run has none). ``work_checksum``'s value
    left out too: it measures the work's matrix, which a checkpoint does not hold, so a resumed
    attempt's differs by design; ``value``, the run's result, a resumed run reproduces exactly."""
    frame = store.metrics_frame([run_id])
    assert not frame.duplicated(["step", "key"]).any(), f"run {run_id} has doubled rows"
    frame = frame[frame["key"] != "resumed_from"]
    return sorted((int(step), str(key), None if key == "work_checksum" else float(value))
                  for step, key, value in zip(frame["step"], frame["key"], frame["value"], strict=True))


def _resumed_from(store: Store, run_id: int) -> list[int]:
    """The steps the run's attempts resumed from (the synthetic family logs ``resumed_from``)."""
    frame = store.metrics_frame([run_id])
    return [int(v) for v in frame[frame["key"] == "resumed_from"]["value"]]


@dataclass
class Study:
    cluster: Cluster
    database: str
    work: Path
    gate: Path
    reference: dict[int, list[tuple[int, str, float | None]]]
    """seed → the rows of that seed's run, undisturbed."""
    proc: subprocess.Popen[str] | None = None

    def store(self) -> Store:
        return Store.open(self.cluster.local_db_url(self.database))

    def command(self) -> list[str]:
        return ["run", "G", "--budget", "tiny", "--seeds", "2", *self.cluster.ray_address_arg()]

    def env(self) -> dict[str, str]:
        return self.cluster.driver_env(TRL_DB=self.cluster.db_url(database=self.database),
                                       TRL_FAMILY_MODULES="synthetic=tactile_rl.runner.synthetic",
                                       TRL_EXPERIMENTS=str(self.work / "experiments.toml"), COLUMNS="200")

    def start(self) -> None:
        self.proc = self.cluster.trl(*self.command(), env=self.env(), cwd=self.work, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT)

    def wait(self, what: str, predicate: Callable[[Store], bool]) -> None:
        store = self.store()
        try:
            deadline = time.monotonic() + CEILING_S
            while not predicate(store):
                if self.proc is not None and self.proc.poll() is not None:
                    pytest.fail(f"the command ended ({self.proc.returncode}) before {what}:\n{self.proc.communicate()[0]}")
                assert time.monotonic() < deadline, f"never {what}"
                time.sleep(0.2)
        finally:
            store.close()

    def at_gate(self) -> None:
        def both_there(store: Store) -> bool:
            runs = store.list_runs()
            return len(runs) == 2 and all(r.status == RunStatus.RUNNING and (store.last_checkpoint_ref(r.id) or "")
                                          .endswith(f"/checkpoint-{GATE_STEP}.json") for r in runs)
        self.wait(f"both runs waited at step {GATE_STEP}", both_there)

    def finish(self) -> tuple[str, list[RunInfo], Store]:
        assert self.proc is not None
        out = self.proc.communicate(timeout=CEILING_S)[0]
        assert self.proc.returncode == 0, out
        assert "Traceback" not in out, out
        store = self.store()
        runs = store.list_runs()
        assert [r.status for r in runs] == [RunStatus.DONE, RunStatus.DONE], out
        for run in runs:  # every row once, none lost: the undisturbed run's
            assert _rows(store, run.id) == self.reference[run.seed], f"run {run.id}\n{out}"
        return out, runs, store


@pytest.fixture
def study(cluster: Cluster, request: pytest.FixtureRequest, tmp_path: Path,
          monkeypatch: pytest.MonkeyPatch) -> Iterator[Study]:
    monkeypatch.setenv("TRL_FAMILY_MODULES", "synthetic=tactile_rl.runner.synthetic")
    name = request.node.name.removeprefix("test_")[:40].replace("-", "_")
    work = cluster.root / f"work-{name}"
    work.mkdir()
    gate = work / "gate"
    (work / "experiments.toml").write_text(_registry(gate))
    # The same runs undisturbed (the gate open), inline, into SQLite here.
    gate.touch()
    ref = Store.open(f"sqlite:///{tmp_path / 'reference.db'}")
    ids = ref.enqueue(load_registry(work / "experiments.toml").expand(["G"], [0, 1], "tiny")).queued
    InlineExecutor().execute(WorkerConfig(db_url=ref.url, runs_root=str(tmp_path / "ref-runs")), ids, lambda e: None)
    reference = {r.seed: _rows(ref, r.id) for r in ref.list_runs()}
    assert all(r.status == RunStatus.DONE for r in ref.list_runs())
    ref.close()
    gate.unlink()
    s = Study(cluster, cluster.new_database(name), work, gate, reference)
    yield s
    gate.touch()  # whatever happened, nothing waits for ever
    for host in cluster.network.hosts.values():
        cluster.network.mend(host)
    if s.proc is not None and s.proc.poll() is None:
        s.proc.kill()
        s.proc.communicate(timeout=60)


def _first_write_after(study: Study, mark: int, since: float) -> float:
    """Seconds from ``since`` until a metric row with an id above ``mark`` is stored."""
    def written(store: Store) -> bool:
        with store.engine.connect() as conn:
            from sqlalchemy import text

            return int(conn.execute(text("SELECT coalesce(max(id), 0) FROM metrics")).scalar_one()) > mark
    study.wait("a metric row was written after the fault", written)
    return time.monotonic() - since


def _max_metric_id(study: Study) -> int:
    from sqlalchemy import text

    store = study.store()
    with store.engine.connect() as conn:
        mark = int(conn.execute(text("SELECT coalesce(max(id), 0) FROM metrics")).scalar_one())
    store.close()
    return mark


def test_postgresql_unreachable_for_20_s_from_every_host_the_runs_wait_and_go_on(study: Study) -> None:
    study.start()
    study.at_gate()
    mark = _max_metric_id(study)
    db = study.cluster.db
    study.cluster.network.cut(db)  # every host loses the database; the database itself lives on
    cut_at = time.monotonic()
    study.gate.touch()  # the runs go on into the outage: their next writes and heartbeats fail
    time.sleep(20)  # the fault's length, not a wait for anything
    study.cluster.network.mend(db)
    recovered = _first_write_after(study, mark, time.monotonic())
    out, runs, store = study.finish()
    attempts = [[a.status for a in store.attempts_of(r.id)] for r in runs]
    assert attempts == [["done"], ["done"]], out  # waited: no run lost, none requeued
    # The hosts' links to the database drop packets, so no connection fails: each write and
    # heartbeat stalls in TCP and goes through once the link is back (retransmission's backoff:
    # the first row some seconds after), with no error to retry.
    store.close()
    print(f"\nfault: PostgreSQL unreachable 20 s — first row {recovered:.1f} s after the link came back, "
          f"command done {time.monotonic() - cut_at:.0f} s after the cut, attempts {attempts}")


def _seeds_on(study: Study, host_name: str) -> set[int]:
    """The seeds of the runs whose Ray task runs on a host (its worker's process title,
    ``ray::trl-G/work/seed<N>/tiny``)."""
    import re

    host = study.cluster.network.hosts[host_name]
    seeds: set[int] = set()
    for pid in study.cluster.network.pids(host):
        try:
            title = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        seeds.update(int(m) for m in re.findall(r"trl-G/work/seed(\d+)/tiny", title))
    return seeds


def test_a_worker_host_cut_off_past_its_lease_has_its_run_finished_elsewhere_and_writes_nothing_more(
        study: Study) -> None:
    """The cut-off host's processes live on, and Ray marks its node dead but never fails the
    task on it (its reply cannot come): the run is taken from it by its lease (the driver's
    ``reclaim_stale``) and resumed on the other host from its checkpoint."""
    cluster = study.cluster
    study.start()
    study.at_gate()
    victim = next(h for h in cluster.workers if _seeds_on(study, h.name))
    (seed,) = _seeds_on(study, victim.name)
    store = study.store()
    (run,) = [r for r in store.list_runs() if r.seed == seed]
    store.close()
    cluster.network.cut(victim)  # its processes go on; nothing of theirs reaches the head or the database
    cut_at = time.monotonic()
    try:
        study.wait(f"run {run.id} was taken from the cut-off host",
                   lambda s: [a.status for a in s.attempts_of(run.id)][:1] == ["lost"])
        taken = time.monotonic() - cut_at
        study.gate.touch()  # both go on: the cut-off task into its outage, the other run to its end,
        # and the lost run on the other host from its checkpoint
        study.wait(f"run {run.id} finished elsewhere", lambda s: s.get_run(run.id).status == RunStatus.DONE)
        done_at = time.monotonic()
        cluster.network.mend(victim)  # back: whatever of it still runs is fenced
        mended = utcnow()
        out, runs, store = study.finish()
        attempts = {r.seed: [a.status for a in store.attempts_of(r.id)] for r in runs}
        assert attempts == {seed: ["lost", "done"], 1 - seed: ["done"]}, out
        assert f"run {run.id}: its task (worker " in out and "silent past the 60 s lease; requeued" in out, out
        # The cut-off task ends (Ray stops the node it declared dead, or the store fences its
        # next write); by then it has written nothing more.
        deadline = time.monotonic() + CEILING_S
        while _seeds_on(study, victim.name):
            assert time.monotonic() < deadline, f"the cut-off task on {victim.name} never ended"
            time.sleep(0.2)
        assert _rows(store, run.id) == study.reference[seed]
        assert _resumed_from(store, run.id) == [GATE_STEP]
        # A fenced worker ends its own attempt when it stops (Store.end_lost_attempt); one that
        # Ray stopped first leaves it ended at its last heartbeat, before the cut.
        first = store.attempts_of(run.id)[0]
        how = "fenced by the store" if first.ended_at is not None and first.ended_at >= mended else "stopped by Ray"
        store.close()
    finally:
        cluster.network.mend(victim)
        cluster.restart_ray(victim)  # the head declared it dead: it joins again for the next test
    print(f"\nfault: worker host cut off — its run requeued {taken:.0f} s after the cut (its 60 s lease) and "
          f"done on the other host {done_at - cut_at:.0f} s after the cut; attempts {attempts[seed]}; "
          f"nothing written by the cut-off host once back (its task {how})")


def test_s3_unreachable_for_20_s_during_a_checkpoint_upload_the_upload_is_retried(study: Study) -> None:
    cluster = study.cluster
    if cluster.s3 is None:
        pytest.skip("no S3 host (moto_server is not installed)")
    study.start()
    study.at_gate()
    cluster.network.cut(cluster.s3)
    cut_at = time.monotonic()
    study.gate.touch()  # the runs' next checkpoints (step 30) are uploaded into the outage
    time.sleep(20)  # the fault's length
    cluster.network.mend(cluster.s3)
    mended_at = time.monotonic()

    def uploaded(store: Store) -> bool:
        return all((store.last_checkpoint_ref(r.id) or "").endswith("/checkpoint-30.json") or
                   r.status == RunStatus.DONE for r in store.list_runs())
    study.wait("the checkpoints after the outage were recorded", uploaded)
    recovered = time.monotonic() - mended_at
    out, runs, store = study.finish()
    attempts = [[a.status for a in store.attempts_of(r.id)] for r in runs]
    assert attempts == [["done"], ["done"]], out
    # In the bucket, each run's folder: no partial upload left, and every recorded checkpoint
    # still there (older ones are pruned) whole: the size and sha256 recorded with it.
    listing = subprocess.run(cluster.head.command(sys.executable, "-c", LIST_BUCKET, cluster.runs_uri),
                             env=cluster.env(cluster.head), capture_output=True, text=True, timeout=120)
    assert listing.returncode == 0, listing.stderr
    objects = {f"s3://{path}": (int(size), digest)
               for path, size, digest in (line.split(" ") for line in listing.stdout.splitlines())}
    for run in runs:
        folder = f"/seed{run.seed}-{run.budget}-{run.settings_hash}/"
        mine = {path: v for path, v in objects.items() if folder in path}
        assert mine and not [p for p in mine if ".part-" in p], mine
        refs = store.checkpoints(run.id)
        assert refs[0].path.endswith(f"/checkpoint-{STEPS - 10}.json"), refs
        assert refs[0].path in mine
        for ref in refs:
            assert ".part-" not in ref.path and ref.sha256
            if ref.path in mine:
                assert mine[ref.path] == (ref.size, ref.sha256), ref
    retried = "retrying in" in out
    print("\n--- trl run said:\n" + out)
    store.close()
    print(f"\nfault: S3 unreachable 20 s — checkpoints recorded {recovered:.1f} s after the link came back "
          f"(command done {time.monotonic() - cut_at:.0f} s after the cut; trl's upload retry "
          f"{'said' if retried else 'not needed: the S3 client waited'}), attempts {attempts}")


LIST_BUCKET = """
import hashlib, sys, pyarrow.fs as fs
from urllib.parse import urlsplit, parse_qs
uri = sys.argv[1]
q = parse_qs(urlsplit(uri).query)
s3 = fs.S3FileSystem(endpoint_override=q["endpoint_override"][0], scheme=q["scheme"][0], region="us-east-1")
base = urlsplit(uri).netloc + urlsplit(uri).path
for info in s3.get_file_info(fs.FileSelector(base, recursive=True)):
    if info.type == fs.FileType.File:
        with s3.open_input_stream(info.path) as f:
            print(info.path, info.size, hashlib.sha256(f.read()).hexdigest())
"""


def test_the_head_hosts_ray_killed_the_same_command_resumes_every_run(study: Study) -> None:
    """Ray keeps the cluster's state in the head's GCS, so the driver cannot outlive it on
    another host (no GCS fault tolerance without Redis): the head's Ray is killed, the
    driver with it, Ray started again, and the same `trl run` finishes every run."""
    cluster = study.cluster
    study.start()
    study.at_gate()
    assert study.proc is not None
    cluster.stop_ray(cluster.head)  # SIGKILL to what ignores SIGTERM: the GCS, the head's raylet
    killed_at = time.monotonic()
    try:
        study.proc.wait(timeout=150)  # Ray ends a driver that lost its GCS for good
        how = f"the driver exited by itself ({study.proc.returncode})"
    except subprocess.TimeoutExpired:
        study.proc.kill()
        study.proc.wait(timeout=60)
        how = "the driver killed"
    exited_s = time.monotonic() - killed_at
    first = study.proc.communicate()[0]
    for host in [cluster.head, *cluster.workers]:
        cluster.restart_ray(host)  # the worker nodes' raylets went with the GCS (or are told to go)
    # The runs' tasks went with the cluster; their runs wait out their lease in the store.
    study.proc = None  # gone; what it said: `first`
    study.wait("the old tasks stopped beating", lambda s: _silent(s, 16))
    store = study.store()
    for run in store.list_runs():
        silence(store, run.id, 61)  # past the 60 s lease, without waiting it out
    store.close()
    study.gate.touch()
    again_at = time.monotonic()
    study.start()  # the same command
    out, runs, store = study.finish()
    attempts = [[a.status for a in store.attempts_of(r.id)] for r in runs]
    assert attempts == [["lost", "done"], ["lost", "done"]], out
    assert [_resumed_from(store, r.id) for r in runs] == [[GATE_STEP], [GATE_STEP]]
    store.close()
    print(f"\nfault: the head's Ray killed — {how} {exited_s:.0f} s after the kill (its last line: "
          f"{first.strip().splitlines()[-1:]}); Ray restarted, the leases past, the same command finished both runs "
          f"from their checkpoints in {time.monotonic() - again_at:.0f} s; attempts {attempts}")


def _silent(store: Store, seconds: float) -> bool:
    """Whether no run has beaten for ``seconds`` (every live task beats every 15 s)."""
    now = utcnow()
    return all(r.heartbeat_at is not None and (now - r.heartbeat_at).total_seconds() > seconds
               for r in store.list_runs())


REAL_STUDY = (("Q", "CLUP", "--task", "bag", "--budget", "small"), ("E1", "--task", "Block", "--budget", "tiny"),
              ("scratch", "--budget", "tiny"))
"""A small real study, the issue's: contour Q and CLUP at ``small``, one tactile and one
curricula run at ``tiny`` (seed 0 each), and the classifier run Q and CLUP need: five runs
of a few seconds each here."""


def _keys(store: Store, run_id: int) -> list[tuple[int, str]]:
    """The run's metric rows as (step, key), checking none is there twice: their values may
    differ between hosts in the last bits (threads, BLAS), their number and keys may not."""
    frame = store.metrics_frame([run_id])
    assert not frame.duplicated(["step", "key"]).any(), f"run {run_id} has doubled rows"
    return sorted(zip(frame["step"].astype(int).tolist(), frame["key"].astype(str).tolist(), strict=True))


def test_a_small_real_study_across_the_hosts_waits_out_a_postgresql_outage(cluster: Cluster, tmp_path: Path) -> None:
    """The real families across the hosts (their runs on the worker hosts, checkpoints in S3)
    with the database cut off from every host for 20 s from the study's first metric row on,
    when its first runs run and the others wait to be claimed: every run done once, with the
    rows (step, key) of the same run undisturbed, inline, into SQLite."""
    here = {k: v for k, v in os.environ.items() if k not in ("TRL_DB", "TRL_RUNS", "TRL_EXPERIMENTS")}
    ref_env = {**here, "TRL_DB": f"sqlite:///{tmp_path / 'reference.db'}", "TRL_RUNS": str(tmp_path / "ref-runs")}
    for args in REAL_STUDY:
        subprocess.run([sys.executable, "-m", "tactile_rl.cli", "queue", *args, "--seeds", "1"], env=ref_env,
                       check=True, capture_output=True, timeout=CEILING_S)
    subprocess.run([sys.executable, "-m", "tactile_rl.cli", "worker", "--workers", "1"], env=ref_env, check=True,
                   capture_output=True, timeout=CEILING_S)
    ref = Store.open(ref_env["TRL_DB"])
    reference = {(r.experiment, r.task): _keys(ref, r.id) for r in ref.list_runs()}
    assert len(reference) == 5 and all(r.status == RunStatus.DONE for r in ref.list_runs())
    ref.close()

    database = cluster.new_database("real_study")
    env = cluster.driver_env(TRL_DB=cluster.db_url(database=database), COLUMNS="200")
    env.pop("TRL_EXPERIMENTS", None)
    for args in REAL_STUDY:
        queued = cluster.trl("queue", *args, "--seeds", "1", env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        assert queued.wait(timeout=CEILING_S) == 0, queued.communicate()[0]
    proc = cluster.trl("worker", *cluster.ray_address_arg(), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    store = Store.open(cluster.local_db_url(database))
    try:
        deadline = time.monotonic() + CEILING_S
        while not len(store.metrics_frame([r.id for r in store.list_runs()])):
            assert proc.poll() is None, proc.communicate()[0]
            assert time.monotonic() < deadline, "the study never wrote a metric row"
            time.sleep(0.2)
        cluster.network.cut(cluster.db)
        cut_at = time.monotonic()
        time.sleep(20)  # the fault's length
        cluster.network.mend(cluster.db)
        out = proc.communicate(timeout=CEILING_S)[0]
        done_s = time.monotonic() - cut_at
    finally:
        cluster.network.mend(cluster.db)
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    assert "Traceback" not in out, out
    runs = store.list_runs()
    assert [r.status for r in runs] == [RunStatus.DONE] * len(reference), out
    assert {(r.experiment, r.task): _keys(store, r.id) for r in runs} == reference
    assert [[a.status for a in store.attempts_of(r.id)] for r in runs] == [["done"]] * len(reference), out
    checkpoints = [ref.path for r in runs for ref in store.checkpoints(r.id)]
    assert checkpoints and all(p.startswith("s3://") for p in checkpoints) or cluster.s3 is None, checkpoints
    store.close()
    print(f"\nfault: PostgreSQL unreachable 20 s during a real study (classifier, Q, CLUP small; E1, scratch tiny) — "
          f"the study done {done_s:.0f} s after the cut; {sum(len(v) for v in reference.values())} rows, "
          f"0 lost, 0 doubled; attempts 1 each")
