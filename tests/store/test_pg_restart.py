"""The PostgreSQL server restarted mid-run (`pg_ctl restart -m fast`, every connection cut):
`trl run Q --budget small --seeds 4 --workers 2` (with the 4 classifier runs Q needs) as a
real process on its own throwaway server. Every run finishes, and every run has exactly the rows an undisturbed run has."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from tactile_rl.specs import PACKAGED_REGISTRY
from tactile_rl.store import RunStatus, Store
from tests.pg import PostgresServer


def test_a_postgresql_restart_mid_run_loses_and_doubles_no_row(tmp_path: Path) -> None:
    # The Q runs are what the restart hits; the classifier runs they need are made small (the
    # registry in the command's folder, which trl reads first), so they cost a loaded machine little.
    small = "[families.contour.budgets.small]\nclassifier_samples = 2000\nclassifier_iterations = 2000\n"
    registry = PACKAGED_REGISTRY.read_text()
    assert small in registry
    (tmp_path / "experiments.toml").write_text(registry.replace(small, small.replace("= 2000", "= 300")))
    with PostgresServer() as server:
        url = server.create_database()
        command = [sys.executable, "-m", "tactile_rl.cli", "--db", url, "--runs-dir", str(tmp_path / "runs"),
                   "run", "Q", "--budget", "small", "--seeds", "4", "--workers", "2"]
        proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env={**os.environ, "COLUMNS": "200"}, cwd=tmp_path)
        store = Store.open(url)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not store.metric_count():
            time.sleep(0.2)  # metrics are arriving: the runs are in the middle
        assert sum(r.status == RunStatus.DONE for r in store.list_runs()) < 4  # restarted mid-command
        store.close()
        server.restart()
        out, _ = proc.communicate(timeout=300)
        assert proc.returncode == 0, out
        assert "Traceback" not in out
        store = Store.open(url)
        runs = store.list_runs()  # the 4 Q runs and the 4 classifier runs they need
        assert len(runs) == 8 and all(r.status == RunStatus.DONE for r in runs)
        frame = store.metrics_frame([r.id for r in runs])
        assert frame.duplicated(["run_id", "step", "key"]).sum() == 0
        # Q at small logs 3,895 rows a run and its classifier run 23 (as measured undisturbed,
        # on SQLite and PostgreSQL alike).
        sizes = frame.groupby("run_id").size().to_dict()
        assert sorted(sizes[r.id] for r in runs) == [23] * 4 + [3895] * 4
        store.close()
