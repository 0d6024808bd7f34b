"""What long runs cost while they run: peak memory, checkpoint size and I/O, CPU per epoch.

Two parts, for runs of a store that a ``trl worker`` on this machine is running:

``sample`` (in the background, beside the workers): every ``--every`` seconds, for each
running run whose worker (``host:pid``) is a process on this host, one CSV row of that
process's resident memory now and its peak (``VmRSS``, ``VmHWM`` of ``/proc/<pid>/status``)
and the run's epochs logged so far. A pool worker runs one run at a time, so its peak is the
run's while it is the worker's first run (the CSV names the pid; a pid that served an
earlier run is marked)::

    nohup python benchmarks/run_resources.py sample --db sqlite:////work/trl-store/headline.db \\
        --csv /work/trl-store/rss.csv --every 60 > /dev/null 2>&1 &

``report``: per run, from the store and that CSV: epochs done, the median CPU seconds per
epoch (``time/epoch_cpu_s``) and wall seconds per epoch (``time/epoch_s``), the newest
checkpoint's size and the wall seconds its write took (``time/checkpoint_s``, the training
loop's own timing), the seconds a verification of it takes now (read and sha256, what a
resume and the run storage's publish do; measured here, once, with the page cache dropped
where this process may), checkpoint I/O (write + verify) as a share of the epoch's wall
time, and the peak RSS the CSV saw::

    python benchmarks/run_resources.py report --db sqlite:////work/trl-store/headline.db \\
        --csv /work/trl-store/rss.csv

Every ratio is within one run: its checkpoint I/O over its own median epoch. What else ran
beside is not recorded here; say it with the numbers.
"""

from __future__ import annotations

import argparse
import csv
import os
import socket
import statistics
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from tactile_rl.families.checkpoint import file_digest
from tactile_rl.store import RunStatus, Store

FIELDS = ["time_utc", "run_id", "label", "pid", "rss_bytes", "peak_rss_bytes", "epochs_logged", "first_run_of_pid"]


def _status_kb(pid: int, field: str) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1])
    except (OSError, ValueError):
        return None
    return None


def _epochs_logged(store: Store, run_id: int) -> int:
    last = store.last_metrics(run_id).get("test/success_rate")
    return 0 if last is None else last[0] + 1


def sample(db: str, out: Path, every: float, once: bool = False) -> None:
    """Append a row per running run of ``db`` on this host to ``out`` every ``every`` seconds."""
    host = socket.gethostname()
    seen: dict[int, int] = {}  # pid → the first run it was seen running
    new = not out.exists()
    with out.open("a", newline="") as f:
        writer = csv.DictWriter(f, FIELDS)
        if new:
            writer.writeheader()
        while True:
            store = Store.open(db)
            try:
                for run in store.list_runs():
                    if run.status != RunStatus.RUNNING or not run.worker or not run.worker.startswith(host + ":"):
                        continue
                    pid = int(run.worker.rsplit(":", 1)[1])
                    rss, peak = _status_kb(pid, "VmRSS"), _status_kb(pid, "VmHWM")
                    if rss is None or peak is None:
                        continue
                    first = seen.setdefault(pid, run.id) == run.id
                    writer.writerow({"time_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"), "run_id": run.id,
                                     "label": run.label, "pid": pid, "rss_bytes": rss * 1024,
                                     "peak_rss_bytes": peak * 1024, "epochs_logged": _epochs_logged(store, run.id),
                                     "first_run_of_pid": int(first)})
                f.flush()
            finally:
                store.close()
            if once:
                return
            time.sleep(every)


def _drop_cache(path: Path) -> None:
    """Ask the kernel to forget the file's cached pages (so a verification reads the disk)."""
    try:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        finally:
            os.close(fd)
    except (OSError, AttributeError):
        pass


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def report(db: str, csv_path: Path | None, runs_root: Path | None) -> list[dict[str, object]]:
    """One row per run with a checkpoint: see the module docstring."""
    store = Store.open(db)
    peaks: dict[int, int] = {}
    if csv_path is not None and csv_path.exists():
        with csv_path.open() as f:
            for row in csv.DictReader(f):
                if row["first_run_of_pid"] == "1":
                    rid = int(row["run_id"])
                    peaks[rid] = max(peaks.get(rid, 0), int(row["peak_rss_bytes"]))
    rows: list[dict[str, object]] = []
    try:
        for run in store.list_runs():
            refs = store.checkpoints(run.id)
            if not refs:
                continue
            frame = store.metrics_frame([run.id], ["time/*", "test/success_rate"])
            by_key = {k: g.sort_values("step") for k, g in frame.groupby("key", observed=True)}
            cpu = by_key.get("time/epoch_cpu_s")
            wall = by_key.get("time/epoch_s")
            write = by_key.get("time/checkpoint_s")
            newest = refs[0]
            path = Path(newest.path)
            if not path.is_absolute() and runs_root is not None:
                path = runs_root / path
            verify_s = float("nan")
            if path.is_file():
                _drop_cache(path)
                t0 = time.perf_counter()
                file_digest(path)
                verify_s = time.perf_counter() - t0
            epoch_wall = _median(list(wall["value"])) if wall is not None else float("nan")
            write_s = float(write["value"].iloc[-1]) if write is not None and len(write) else float("nan")
            rows.append({
                "run": run.id, "label": run.label, "status": run.status.value,
                "epochs": int(cpu["step"].max()) + 1 if cpu is not None and len(cpu) else 0,
                "cpu_min_per_epoch_median": _median(list(cpu["value"])) / 60 if cpu is not None else float("nan"),
                "cpu_min_per_epoch_range": (f"{cpu['value'].min() / 60:.1f}–{cpu['value'].max() / 60:.1f}"
                                            if cpu is not None and len(cpu) else ""),
                "wall_min_per_epoch_median": epoch_wall / 60,
                "checkpoint": path.name, "checkpoint_gb": (newest.size or 0) / 1e9,
                "write_s": write_s, "verify_s": verify_s,
                "io_share_of_epoch": (write_s + verify_s) / epoch_wall if epoch_wall == epoch_wall else float("nan"),
                "peak_rss_gb": peaks[run.id] / 1e9 if run.id in peaks else float("nan"),
            })
    finally:
        store.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    s = sub.add_parser("sample", help="sample the running runs' memory into a CSV, every --every seconds")
    s.add_argument("--db", required=True)
    s.add_argument("--csv", type=Path, required=True)
    s.add_argument("--every", type=float, default=60.0)
    s.add_argument("--once", action="store_true", help="one sample, then exit")
    r = sub.add_parser("report", help="per run: CPU per epoch, checkpoint size and I/O, peak RSS")
    r.add_argument("--db", required=True)
    r.add_argument("--csv", type=Path, default=None)
    r.add_argument("--runs-dir", type=Path, default=None, help="where relative checkpoint paths live")
    args = parser.parse_args(argv)
    if args.command == "sample":
        sample(args.db, args.csv, args.every, args.once)
        return 0
    rows = report(args.db, args.csv, args.runs_dir)
    if not rows:
        print("no run with a checkpoint in the store yet", file=sys.stderr)
        return 1
    for row in rows:
        print(" · ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
