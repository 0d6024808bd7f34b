"""Cost measurements: what ``trl plan`` measured, on which machine, with which code.

A cost measurement is the CPU-seconds of one item of a family's cost part in one cost class
(``tactile_rl/families/costs.py``). :func:`find_measurements` returns the newest one of
each class measured on a machine with a package version; :func:`add_measurement` records
a new one. Functions of a :class:`~tactile_rl.store.Store` (kept apart from ``store.py``).

They are kept in the table named ``calibrations`` (:class:`~tactile_rl.store.models.CostMeasurement`:
renaming the table would take a schema migration on both backends). A store created before
this table existed gets it on its first measurement (``CREATE TABLE`` if missing); until then
it simply has none.
"""

from __future__ import annotations

import hashlib
import os
import platform
import socket
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import func, insert, select
from sqlalchemy.exc import DatabaseError, OperationalError
from sqlalchemy.orm import Session

from tactile_rl.store.models import CostMeasurement
from tactile_rl.store.store import Store


@dataclass(frozen=True)
class Machine:
    """Where a cost measurement was taken."""

    hostname: str
    cpu: str
    """CPU model and count (``Intel(R) Xeon(R) Processor @ 2.60GHz × 2``)."""
    platform: str
    """OS and architecture (``Linux x86_64``)."""

    def describe(self) -> str:
        return f"{self.hostname} ({self.cpu}, {self.platform})"


def this_machine() -> Machine:
    """This machine: its hostname, CPU model (``/proc/cpuinfo``, else ``platform``) and count."""
    model = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    model = model or platform.processor() or platform.machine() or "unknown CPU"
    return Machine(socket.gethostname(), f"{model} × {os.cpu_count() or 1}",
                   f"{platform.system()} {platform.machine()}")


@dataclass(frozen=True)
class MeasurementInfo:
    """One cost measurement (a row of the ``calibrations`` table)."""

    id: int
    family: str
    part: str
    cost_class: str
    """The cost class as canonical JSON."""
    cpu_s_per_item: float
    detail: str
    machine: Machine
    package_version: str
    git_revision: str | None
    load_average: float | None
    measured_at: datetime
    """UTC, without tzinfo."""

    @classmethod
    def of(cls, row: CostMeasurement) -> MeasurementInfo:
        return cls(row.id, row.family, row.part, row.cost_class, row.cpu_s_per_item, row.detail,
                   Machine(row.hostname, row.cpu, row.platform), row.package_version, row.git_revision,
                   row.load_average, row.measured_at)


def class_hash(family: str, part: str, cost_class: str) -> str:
    return hashlib.sha256(f"{family}\0{part}\0{cost_class}".encode()).hexdigest()[:16]


def _has_table(store: Store) -> bool:
    with store.engine.connect() as conn:
        return store.engine.dialect.has_table(conn, CostMeasurement.__tablename__)


def find_measurements(store: Store, machine: Machine, package_version: str) -> dict[tuple[str, str, str], MeasurementInfo]:
    """The newest measurement of every (family, part, cost class) measured on ``machine``
    with ``package_version``."""
    if not _has_table(store):
        return {}
    newest = (select(func.max(CostMeasurement.id))
              .where(CostMeasurement.hostname == machine.hostname, CostMeasurement.cpu == machine.cpu,
                     CostMeasurement.platform == machine.platform, CostMeasurement.package_version == package_version)
              .group_by(CostMeasurement.family, CostMeasurement.part, CostMeasurement.class_hash))
    with Session(store.engine) as s:
        infos = [MeasurementInfo.of(row) for row in s.scalars(select(CostMeasurement).where(CostMeasurement.id.in_(newest)))]
    return {(info.family, info.part, info.cost_class): info for info in infos}


def add_measurement(store: Store, family: str, part: str, cost_class: str, cpu_s_per_item: float, detail: str,
                    machine: Machine, package_version: str, git_revision: str | None,
                    load_average: float | None = None) -> MeasurementInfo:
    """Record one measurement; returns it as stored."""
    values = {
        "family": family, "part": part, "cost_class": cost_class,
        "class_hash": class_hash(family, part, cost_class), "cpu_s_per_item": float(cpu_s_per_item),
        "detail": detail, "hostname": machine.hostname, "cpu": machine.cpu, "platform": machine.platform,
        "package_version": package_version, "git_revision": git_revision, "load_average": load_average,
        "measured_at": store.clock(),
    }
    if not _has_table(store):
        try:
            CostMeasurement.__table__.create(store.engine, checkfirst=True)  # type: ignore[attr-defined]
        except (OperationalError, DatabaseError):
            if not _has_table(store):  # not another process creating it at the same moment
                raise
    with store.engine.begin() as conn:
        new_id = conn.execute(insert(CostMeasurement).values(**values).returning(CostMeasurement.id)).scalar_one()
    return MeasurementInfo(int(new_id), family, part, cost_class, float(cpu_s_per_item), detail, machine,
                           package_version, git_revision, load_average, values["measured_at"])  # type: ignore[arg-type]


def measurement_count(store: Store) -> int:
    """Cost measurements stored (0 where the table does not exist yet)."""
    if not _has_table(store):
        return 0
    with store.engine.connect() as conn:
        return int(conn.scalar(select(func.count()).select_from(CostMeasurement)) or 0)
