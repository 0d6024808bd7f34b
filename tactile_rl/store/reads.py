"""Reads: runs, their attempts, metrics and artifacts, as plain data and as pandas frames
(what commands print and reports draw from). A mixin of :class:`~tactile_rl.store.Store`.

pandas is imported only where a frame is built, so worker processes start quickly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sqlalchemy import Engine, and_, func, or_, select
from sqlalchemy.orm import Session
from sqlalchemy.sql.elements import ColumnElement

from tactile_rl.store.models import Artifact, Attempt, Metric, Run, RunStatus
from tactile_rl.store.records import AttemptInfo, CheckpointRef, RunInfo

if TYPE_CHECKING:  # workers write through the store without loading pandas
    import pandas as pd


class ReadsMixin:
    """What the store holds, read back."""

    engine: Engine
    clock: Callable[[], datetime]

    # ------------------------------------------------------------------- attempts
    def attempts_of(self, run_id: int) -> list[AttemptInfo]:
        with Session(self.engine) as s:
            rows = s.scalars(select(Attempt).where(Attempt.run_id == run_id).order_by(Attempt.number)).all()
            return [AttemptInfo(a.number, a.worker, a.started_at, a.ended_at, a.status) for a in rows]

    def attempt_totals(self, run_ids: Sequence[int]) -> dict[int, tuple[int, float]]:
        """run id → (attempts made, seconds over all attempts); a running attempt counts until now."""
        now = self.clock()
        totals: dict[int, tuple[int, float]] = {}
        with Session(self.engine) as s:
            rows = s.execute(
                select(Attempt.run_id, Attempt.started_at, Attempt.ended_at).where(Attempt.run_id.in_(list(run_ids)))
            ).all()
        for run_id, started, ended in rows:
            tries, seconds = totals.get(run_id, (0, 0.0))
            totals[run_id] = (tries + 1, seconds + ((ended or now) - started).total_seconds())
        return totals

    # -------------------------------------------------------------------- reading
    def get_run(self, run_id: int) -> RunInfo | None:
        with Session(self.engine) as s:
            run = s.get(Run, run_id)
            return RunInfo.of(run) if run else None

    def list_runs(self, run_ids: Sequence[int] | None = None, family: str | None = None) -> list[RunInfo]:
        with Session(self.engine) as s:
            query = select(Run).order_by(Run.id)
            if run_ids is not None:
                query = query.where(Run.id.in_(list(run_ids)))
            if family is not None:
                query = query.where(Run.family == family)
            return [RunInfo.of(r) for r in s.scalars(query)]

    def status_counts(self) -> list[dict[str, Any]]:
        """Runs per (family, experiment, budget, status)."""
        with Session(self.engine) as s:
            rows = s.execute(
                select(Run.family, Run.experiment, Run.budget, Run.status, func.count())
                .group_by(Run.family, Run.experiment, Run.budget, Run.status)
                .order_by(Run.family, Run.experiment, Run.budget, Run.status)
            ).all()
        return [
            {"family": f, "experiment": e, "budget": b, "status": st, "runs": n}
            for f, e, b, st, n in rows
        ]

    def last_checkpoint(self, run_id: int) -> Path | None:
        path = self.last_checkpoint_ref(run_id)
        return Path(path) if path else None

    def last_checkpoint_ref(self, run_id: int) -> str | None:
        """The last checkpoint as recorded: a local path or a run-storage URI."""
        with Session(self.engine) as s:
            path = s.scalar(
                select(Artifact.path)
                .where(Artifact.run_id == run_id, Artifact.kind == "checkpoint")
                .order_by(Artifact.id.desc())
                .limit(1)
            )
        return path or None

    def checkpoints(self, run_id: int) -> list[CheckpointRef]:
        """The run's recorded checkpoints, newest first (a path recorded twice: its newest row)."""
        with Session(self.engine) as s:
            rows = s.execute(
                select(Artifact.id, Artifact.path, Artifact.size, Artifact.sha256, Artifact.metric_mark)
                .where(Artifact.run_id == run_id, Artifact.kind == "checkpoint")
                .order_by(Artifact.id.desc())
            ).all()
        seen: set[str] = set()
        out = []
        for row in rows:
            if row.path not in seen:
                seen.add(row.path)
                out.append(CheckpointRef(row.id, row.path, row.size, row.sha256, row.metric_mark))
        return out

    def last_metrics(self, run_id: int) -> dict[str, tuple[int, float]]:
        """Each key's value at its last step: key → (step, value)."""
        latest = (
            select(Metric.key, func.max(Metric.id).label("mid"))
            .where(Metric.run_id == run_id)
            .group_by(Metric.key)
            .subquery()
        )
        with Session(self.engine) as s:
            rows = s.execute(
                select(Metric.key, Metric.step, Metric.value).join(latest, Metric.id == latest.c.mid)
            ).all()
        return {k: (step, math.nan if v is None else v) for k, step, v in rows}

    def metric_count(self, run_id: int | None = None) -> int:
        with Session(self.engine) as s:
            query = select(func.count()).select_from(Metric)
            if run_id is not None:
                query = query.where(Metric.run_id == run_id)
            return int(s.scalar(query) or 0)

    def runs_frame(self, family: str | None = None, statuses: Sequence[RunStatus] | None = None) -> pd.DataFrame:
        """One row per run, in id order: ``run_id, experiment, family, task, seed, budget,
        status, attempts, settings, settings_hash, started_at, finished_at``."""
        import pandas as pd

        query = select(
            Run.id.label("run_id"), Run.experiment, Run.family, Run.task, Run.seed, Run.budget,
            Run.status, Run.attempts, Run.settings, Run.settings_hash, Run.started_at, Run.finished_at,
        ).order_by(Run.id)
        if family is not None:
            query = query.where(Run.family == family)
        if statuses is not None:
            query = query.where(Run.status.in_(list(statuses)))
        with Session(self.engine) as s:
            rows = s.execute(query).all()
        columns = ["run_id", "experiment", "family", "task", "seed", "budget", "status",
                   "attempts", "settings", "settings_hash", "started_at", "finished_at"]
        return pd.DataFrame([tuple(r) for r in rows], columns=columns)

    def metrics_frame(
        self, run_ids: Sequence[int] | None = None, keys: Sequence[str] | None = None
    ) -> pd.DataFrame:
        """Long-format metrics ``run_id, step, key, value, wall_s``.

        ``keys`` holds exact keys and ``prefix*`` patterns; None means every key.
        """
        import pandas as pd

        query = select(Metric.run_id, Metric.step, Metric.key, Metric.value, Metric.wall_s)
        if run_ids is not None:
            query = query.where(Metric.run_id.in_(list(run_ids)))
        if keys is not None:
            exact = [k for k in keys if not k.endswith("*")]
            prefixes = [k[:-1] for k in keys if k.endswith("*")]
            conditions: list[ColumnElement[bool]] = []
            if exact:
                conditions.append(Metric.key.in_(exact))
            # A prefix as a key range ('quarter/' ≤ key < 'quarter0') lets the index serve it.
            conditions.extend(and_(Metric.key >= p, Metric.key < _prefix_end(p)) for p in prefixes if p)
            if "" in prefixes:
                conditions.append(Metric.key.is_not(None))
            if not conditions:
                return pd.DataFrame(columns=["run_id", "step", "key", "value", "wall_s"])
            query = query.where(or_(*conditions))
        frame = self._fetch_frame(query, ["run_id", "step", "key", "value", "wall_s"])
        frame["value"] = frame["value"].astype(float)  # NULL (stored NaN) → NaN
        # Few distinct keys, many rows: a categorical makes filtering and grouping fast.
        frame["key"] = frame["key"].astype("category")
        return frame.sort_values(["run_id", "key", "step"], kind="stable", ignore_index=True)

    def _fetch_frame(self, query: Any, columns: list[str]) -> pd.DataFrame:
        """Run a SQLAlchemy select on the driver's cursor and build a frame from plain tuples.

        The statement is compiled by SQLAlchemy with bound parameters; skipping its Row
        objects makes a million-row read several times faster.
        """
        import pandas as pd

        compiled = query.compile(dialect=self.engine.dialect, compile_kwargs={"render_postcompile": True})
        with self.engine.connect() as conn:
            cursor = conn.connection.driver_connection.cursor()  # type: ignore[union-attr]
            try:
                if compiled.positiontup is not None:
                    cursor.execute(str(compiled), tuple(compiled.params[name] for name in compiled.positiontup))
                else:
                    cursor.execute(str(compiled), compiled.params)
                data = cursor.fetchall()
            finally:
                cursor.close()
        return pd.DataFrame.from_records(data, columns=columns, coerce_float=True)

    def attempts_frame(self, run_ids: Sequence[int] | None = None) -> pd.DataFrame:
        """One row per attempt, in run and number order: ``run_id, number, started_at,
        ended_at, status`` (UTC, without tzinfo; ``ended_at`` None while it runs, a lost
        attempt's last heartbeat). Reports place a run's metric rows in time with it (a row's
        ``wall_s`` counts from its attempt's start)."""
        import pandas as pd

        query = select(Attempt.run_id, Attempt.number, Attempt.started_at, Attempt.ended_at,
                       Attempt.status).order_by(Attempt.run_id, Attempt.number)
        if run_ids is not None:
            query = query.where(Attempt.run_id.in_(list(run_ids)))
        with Session(self.engine) as s:
            rows = s.execute(query).all()
        return pd.DataFrame([tuple(r) for r in rows], columns=["run_id", "number", "started_at", "ended_at", "status"])

    def artifacts_frame(self, run_ids: Sequence[int] | None = None) -> pd.DataFrame:
        import pandas as pd

        query = select(Artifact.run_id, Artifact.kind, Artifact.path, Artifact.created_at).order_by(Artifact.id)
        if run_ids is not None:
            query = query.where(Artifact.run_id.in_(list(run_ids)))
        with Session(self.engine) as s:
            rows = s.execute(query).all()
        return pd.DataFrame([tuple(r) for r in rows], columns=["run_id", "kind", "path", "created_at"])


def _prefix_end(prefix: str) -> str:
    """The smallest string greater than every string that starts with ``prefix``."""
    return prefix[:-1] + chr(ord(prefix[-1]) + 1)

