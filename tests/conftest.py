"""Shared fixtures: a registry with the runner's synthetic family, and stores on SQLite and PostgreSQL."""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from tests.pg import PostgresServer, PostgresUnavailable
from tests.s3 import CREDENTIALS as S3_CREDENTIALS
from tests.s3 import MotoServer, S3Unavailable

SYNTHETIC_REGISTRY = """
schema = 1
[families.synthetic]
title = "synthetic workload"
[families.synthetic.budgets.tiny]
steps = 10
[families.synthetic.budgets.small]
steps = 30
work = 5
[families.synthetic.budgets.paper]
steps = 60

[[experiments]]
id = "S1"
family = "synthetic"
tasks = ["work"]

[[experiments]]
id = "S2"
family = "synthetic"
tasks = ["work"]
settings = { fail_at_step = 3 }

[[experiments]]
id = "CRASH"
family = "synthetic"
tasks = ["work"]
settings = { crash_at_step = 6, checkpoint_every = 4 }
"""


def synthetic_registry(tiny: Mapping[str, object], experiments: Mapping[str, Mapping[str, object]]) -> str:
    """A registry of the runner's synthetic family: its ``tiny`` budget's settings (``small``
    and ``paper`` declared, empty) and each experiment, by id, on the task ``work`` with its
    settings. Values are numbers, booleans or strings (a path: ``str(gate)``).

    Example: ``synthetic_registry({"steps": 40}, {"R": {"wait_at_step": 20, "wait_for": str(gate)}})``.
    """
    def value(v: object) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int | float):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)  # a TOML basic string
        raise TypeError(f"synthetic_registry: {v!r} is not a number, a boolean or a string")

    def table(settings: Mapping[str, object]) -> str:
        return ", ".join(f"{k} = {value(v)}" for k, v in settings.items())

    lines = ["schema = 1", "[families.synthetic]", "[families.synthetic.budgets.tiny]",
             *(f"{k} = {value(v)}" for k, v in tiny.items()),
             "[families.synthetic.budgets.small]", "[families.synthetic.budgets.paper]"]
    for exp_id, settings in experiments.items():
        lines += ["[[experiments]]", f"id = {value(exp_id)}", 'family = "synthetic"', 'tasks = ["work"]']
        if settings:
            lines.append(f"settings = {{ {table(settings)} }}")
    return "\n".join(lines) + "\n"


@pytest.fixture
def synthetic(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """A working directory whose registry holds the synthetic family; returns the registry path."""
    monkeypatch.setenv("TRL_FAMILY_MODULES", "synthetic=tactile_rl.runner.synthetic")
    registry = tmp_path / "experiments.toml"
    registry.write_text(SYNTHETIC_REGISTRY)
    monkeypatch.setenv("TRL_EXPERIMENTS", str(registry))
    monkeypatch.setenv("TRL_DB", f"sqlite:///{tmp_path / 'results.db'}")
    monkeypatch.chdir(tmp_path)
    return registry


class Clock:
    """A store's clock (``Store.open(url, clock=Clock())``) that stands still until the test
    moves it: a lease runs out because the test says so, not because it waited. It starts at
    the real time now, so rows it stamps sort with those of stores on the real clock."""

    def __init__(self) -> None:
        self.now = datetime.now(UTC).replace(tzinfo=None)

    def __call__(self) -> datetime:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += timedelta(seconds=seconds)


@pytest.fixture
def clock() -> Clock:
    return Clock()


def silence(store: object, run_id: int, seconds: float) -> None:
    """The run's worker last beat ``seconds`` ago: its heartbeat moved into the past, on
    either backend. Tests of dead or paused workers use it instead of waiting out a short
    lease, so that their leases can be long enough for any loaded machine. It is for runs
    another process requeues (a worker, an executor, a command: their stores keep the real
    clock); a test whose own store requeues gives that store a :class:`Clock` instead."""
    from sqlalchemy import update

    from tactile_rl.store.models import Run

    past = datetime.now(UTC).replace(tzinfo=None) - timedelta(seconds=seconds)
    with store.engine.begin() as conn:  # type: ignore[attr-defined]
        conn.execute(update(Run).where(Run.id == run_id).values(heartbeat_at=past))


# ---------------------------------------------------------------- PostgreSQL
@pytest.fixture(scope="session")
def pg_server() -> Iterator[PostgresServer]:
    """One throwaway PostgreSQL server for the whole session (see tests/pg.py).

    Fails, never skips, where the server binaries are missing: CI must test both backends.
    """
    try:
        server = PostgresServer()
    except PostgresUnavailable as exc:
        pytest.fail(str(exc), pytrace=False)
    with server:
        yield server


@pytest.fixture
def pg_url(pg_server: PostgresServer) -> Iterator[str]:
    """A fresh, empty PostgreSQL database for one test; dropped afterwards."""
    url = pg_server.create_database()
    yield url
    pg_server.drop_database(url)


BACKENDS = ("sqlite", "postgresql")


@pytest.fixture(params=BACKENDS)
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A new store URL on each backend: a SQLite file in ``tmp_path``, or a fresh PostgreSQL database."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'results.db'}"
    return str(request.getfixturevalue("pg_url"))


# ---------------------------------------------------------------- S3 (moto)
@pytest.fixture(scope="session")
def moto_server() -> Iterator[MotoServer]:
    """One real S3 endpoint (moto_server on loopback) for the session; fails, never skips."""
    try:
        server = MotoServer()
    except S3Unavailable as exc:
        pytest.fail(str(exc), pytrace=False)
    with server:
        yield server


@pytest.fixture
def s3_uri(moto_server: MotoServer, monkeypatch: pytest.MonkeyPatch) -> str:
    """Run storage in a fresh bucket of the session's S3 endpoint, credentials in the environment."""
    for key, value in S3_CREDENTIALS.items():
        monkeypatch.setenv(key, value)
    return moto_server.uri(moto_server.create_bucket())
