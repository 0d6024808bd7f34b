"""No secret leaves the process: a store password shows up in no output and no file.

A role with a sentinel password, on the session's throwaway PostgreSQL server with
password authentication required for that role (``scram-sha-256`` in ``pg_hba.conf``), runs
the contour study at the tiny budget through every command. The sentinel must appear in
no command's output, in no file the commands write (runs, exports, tables, figures and
their metadata, PDF streams inflated, parquet read back) and in no row of the store; the
masked URL must appear where the store is named, so the scan is seen to find what it
looks for. A wrong password is one line on stderr without it, exit 2.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote, quote_plus

import pytest

from tactile_rl.cli import main
from tactile_rl.store import display_url
from tests.pg import PostgresServer

SENTINEL = "S3ntinelPw-xyz"
WRONG = "Wr0ngSentinel-qrs"


def encodings(secret: str) -> list[bytes]:
    """Every way a file could hold ``secret``: UTF-8, UTF-16 either way, URL-quoted, and
    UTF-16BE as hex (how matplotlib writes a non-ASCII PDF string)."""
    forms = {secret, quote(secret, safe=""), quote_plus(secret)}
    out: list[bytes] = []
    for form in forms:
        out += [form.encode(), form.encode("utf-16-be"), form.encode("utf-16-le")]
        hex16 = form.encode("utf-16-be").hex()
        out += [hex16.encode(), hex16.upper().encode()]
    return out


def readable_parts(path: Path) -> list[bytes]:
    """The file's bytes, plus every zlib stream inside it inflated (PDF streams, compressed
    PNG text), plus a parquet file's cells read back (its pages are compressed)."""
    data = path.read_bytes()
    parts = [data]
    for match in re.finditer(rb"stream\r?\n", data):
        try:
            parts.append(zlib.decompressobj().decompress(data[match.end():]))
        except zlib.error:
            pass
    if path.suffix == ".parquet":
        import pandas as pd

        frame = pd.read_parquet(path)
        parts.append(frame.to_csv(index=False).encode())
    return parts


def squash(text: str) -> str:
    """``text`` without whitespace and box-drawing characters: a terminal table that wraps
    or folds a long URL over lines (rich does) still holds it in one piece here."""
    return re.sub(r"[\s\u2500-\u257f]", "", text)


def contains(path_or_text: Path | str, secret: str) -> bool:
    """Whether ``secret`` is in the file (see :func:`readable_parts`) or the printed text,
    in any encoding of :func:`encodings`, also once lines that wrap it are joined."""
    if isinstance(path_or_text, Path):
        parts = readable_parts(path_or_text)
    else:
        parts = [path_or_text.encode(), squash(path_or_text).encode()]
    return any(needle in part for part in parts for needle in encodings(secret))


@dataclass
class SecretStore:
    server: PostgresServer
    role: str
    database: str

    def url(self, password: str = SENTINEL) -> str:
        return f"postgresql+psycopg://{self.role}:{password}@127.0.0.1:{self.server.port}/{self.database}"

    @property
    def masked(self) -> str:
        return f"postgresql+psycopg://{self.role}:***@127.0.0.1:{self.server.port}/{self.database}"

    def table_text(self) -> str:
        """Every row of every table of the store, as text."""
        import psycopg

        with psycopg.connect(host="127.0.0.1", port=self.server.port, user="postgres", dbname=self.database) as conn:
            tables = [r[0] for r in conn.execute(
                "SELECT tablename FROM pg_tables WHERE schemaname = 'public'").fetchall()]
            return "\n".join(str(conn.execute(f'SELECT * FROM "{t}"').fetchall()) for t in tables)


def _require_password(server: PostgresServer, role: str) -> None:
    """Put a ``scram-sha-256`` line for ``role`` above initdb's ``trust`` lines and reload;
    wait until a connection without the password is refused."""
    import psycopg

    assert server.root is not None
    hba = server.root / "data" / "pg_hba.conf"
    line = f"host all {role} 127.0.0.1/32 scram-sha-256\n"
    text = hba.read_text()
    if line not in text:
        hba.write_text(line + text)  # same file, same owner
    server._admin("SELECT pg_reload_conf()")
    deadline = time.monotonic() + 10
    while True:
        try:
            with psycopg.connect(host="127.0.0.1", port=server.port, user=role, dbname="postgres"):
                pass
        except psycopg.OperationalError as exc:
            if "password" in str(exc):
                return
            raise
        assert time.monotonic() < deadline, "the server still lets the role in without a password"
        time.sleep(0.1)


@pytest.fixture
def secret_store(pg_server: PostgresServer) -> Iterator[SecretStore]:
    """A fresh database owned by a role whose password is :data:`SENTINEL`, which the
    server checks (scram-sha-256)."""
    role = f"trl_secret_{os.getpid()}"
    admin_url = pg_server.create_database()
    database = admin_url.rsplit("/", 1)[1]
    pg_server._admin(f'DROP ROLE IF EXISTS "{role}"')
    pg_server._admin(f"CREATE ROLE \"{role}\" LOGIN PASSWORD '{SENTINEL}'")
    pg_server._admin(f'ALTER DATABASE "{database}" OWNER TO "{role}"')
    _require_password(pg_server, role)
    yield SecretStore(pg_server, role, database)
    pg_server.drop_database(admin_url)
    pg_server._admin(f'DROP ROLE IF EXISTS "{role}"')


def test_display_url_masks_passwords_and_keeps_other_urls_as_given() -> None:
    assert display_url("sqlite:///results.db") == "sqlite:///results.db"
    assert display_url("sqlite:////tmp/a b/r.db") == "sqlite:////tmp/a b/r.db"
    assert display_url("postgresql+psycopg://trl@db:5432/trl") == "postgresql+psycopg://trl@db:5432/trl"
    assert display_url(f"postgresql+psycopg://trl:{SENTINEL}@db/trl") == "postgresql+psycopg://trl:***@db/trl"
    assert display_url(f"postgresql+psycopg://trl:{quote(SENTINEL + '@/:', safe='')}@db/trl") == \
        "postgresql+psycopg://trl:***@db/trl"
    assert display_url(f"postgresql+psycopg://trl@db/trl?password={SENTINEL}&sslmode=require") == \
        "postgresql+psycopg://trl@db/trl?password=***&sslmode=require"
    # A string SQLAlchemy cannot parse is masked by pattern.
    assert SENTINEL not in display_url(f"postgresql+psycopg//trl:{SENTINEL}@db/trl")


def test_no_command_output_or_written_file_holds_the_password(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, secret_store: SecretStore
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("TRL_EXPERIMENTS", raising=False)
    monkeypatch.delenv("TRL_RUNS", raising=False)
    url, masked = secret_store.url(), secret_store.masked
    outputs: list[tuple[str, str]] = []

    def trl(*args: str, code: int = 0, db: bool = True) -> str:
        argv = ["--db", url, *args] if db else list(args)
        got = main(argv)
        out, err = capsys.readouterr()
        name = " ".join(args)
        assert got == code, f"trl {name}: exit {got}\n{out}\n{err}"
        outputs.append((name, out + err))
        if code == 2:
            assert out == "" and len(err.splitlines()) == 1, f"trl {name}: not one line\n{out}\n{err}"
        return out + err

    trl("list")
    trl("queue", "Q", "--budget", "tiny", "--seeds", "1")
    assert squash(f"Runs in {masked}") in squash(trl("status"))
    assert json.loads(trl("status", "--json"))["store"] == masked
    trl("run", "contour", "--budget", "tiny", "--seeds", "1", "--workers", "2")  # pool workers open the store
    assert "already done" in trl("run", "Q", "--budget", "tiny", "--seeds", "1")
    trl("worker")
    trl("status")
    trl("status", "--json")
    trl("show", "1")
    trl("show", "3")
    assert masked in trl("show", "99", code=2)
    assert squash(masked) in squash(trl("plan", "contour", "--budget", "tiny", "--seeds", "1"))
    trl("plan", "Q", "--budget", "tiny", "--seeds", "1", "--json")
    trl("requeue", "1", code=2)
    assert masked in trl("requeue", "99", code=2)
    trl("requeue", "--stale")
    for fmt in ("csv", "parquet", "tensorboard"):
        trl("export", "--out", str(tmp_path / f"exported-{fmt}"), "--format", fmt)
    for fmt in ("rich", "markdown", "csv", "latex", "json"):
        trl("report", "tables", "--format", fmt)
    trl("report", "tables", "--format", "json", "--include-unfinished")
    assert squash(masked) in squash(trl("report", "tables", "--family", "curricula"))  # "nothing to report … in <store>"
    for fmt in ("png", "pdf", "svg"):
        trl("report", "figures", "--out", str(tmp_path / f"figures-{fmt}"), "--format", fmt)
    trl("version", db=False)
    monkeypatch.setenv("TRL_DB", url)
    trl("--help", db=False)
    trl("status", db=False)

    tables = json.loads(dict(outputs)["report tables --format json"])
    assert tables and all(f"store {masked}" in t["provenance"] for t in tables)  # analyses add the code after it
    for name, text in outputs:
        assert not contains(text, SENTINEL), f"trl {name} printed the password:\n{text}"

    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    kinds = {p.suffix for p in files}
    assert {".csv", ".parquet", ".png", ".pdf", ".svg", ".ckpt"} <= kinds, kinds  # .ckpt: the classifier
    for path in files:
        assert not contains(path, SENTINEL), f"{path} holds the password"
    figures = [p for p in files if p.suffix in (".png", ".pdf", ".svg")]
    assert len(figures) >= 9
    for path in figures:  # the provenance, masked, is in every figure's metadata: the scan reads it
        assert contains(path, masked), f"{path}: no provenance in its metadata"
    events = [p for p in files if p.name.startswith("events.out.tfevents.")]
    assert len(events) == 4  # one per stored run: the classifier, Q, CLUP and Q-decay at seed 0
    for path in events:  # each run's text names the store, masked: the scan reads it
        assert contains(path, masked), f"{path}: the store is not named in its run text"
    assert not contains(secret_store.table_text(), SENTINEL)


def test_a_wrong_password_is_one_line_without_it_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], secret_store: SecretStore
) -> None:
    wrong = secret_store.url(WRONG)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    for args, extra_env in ((["--db", wrong, "status"], {}),
                            (["run", "Q", "--budget", "tiny", "--seeds", "1"], {"TRL_DB": wrong}),
                            (["--db", secret_store.url(quote(WRONG + "@/:", safe="")), "report", "tables"], {})):
        result = subprocess.run([sys.executable, "-m", "tactile_rl.cli", *args], cwd=tmp_path, env={**env, **extra_env},
                                capture_output=True, text=True, timeout=120, check=False)
        assert result.returncode == 2, result.stderr
        assert result.stdout == ""
        lines = result.stderr.splitlines()
        assert len(lines) == 1, result.stderr
        assert lines[0].startswith(f"error: --db {secret_store.masked}: cannot open the store (")
        assert "password authentication failed" in lines[0]
        assert not contains(result.stderr, WRONG) and not contains(result.stderr, SENTINEL)
    assert secret_store.table_text() == ""  # the store untouched: no tables
    assert not list(tmp_path.iterdir())  # and nothing written here

    # A password in the query string, a URL SQLAlchemy cannot parse, a missing driver.
    query = (f"postgresql+psycopg://{secret_store.role}@127.0.0.1:{secret_store.server.port}/"
             f"{secret_store.database}?password={WRONG}")
    for db in (query, f"postgresql+psycopg//{secret_store.role}:{WRONG}@127.0.0.1/trl",
               f"postgresql+nodriver://{secret_store.role}:{WRONG}@127.0.0.1/trl"):
        assert main(["--db", db, "status"]) == 2
        out, err = capsys.readouterr()
        assert out == "" and len(err.splitlines()) == 1 and err.startswith("error: --db "), err
        assert not contains(err, WRONG), err

    # --debug shows the traceback (and still exits 2, issue 30 part 4): that too names no password.
    assert main(["--debug", "--db", wrong, "status"]) == 2
    shown = capsys.readouterr().err
    assert shown.startswith("Traceback (most recent call last):") and "StoreError" in shown
    assert "password authentication failed" in shown
    assert not contains(shown, WRONG)


OTHER_SETTINGS = """
[[experiments]]
id = "scratch-g98"
family = "curricula"
title = "pick-and-place from scratch with gamma 0.98 (a test's other settings)"
tasks = ["pick_place"]
in_group = false
settings = { curriculum = "all", phases = ["pick_place"], gamma = 0.98, timesteps = { pick_place = 128 } }
"""


def test_a_checkpoint_of_another_run_or_other_settings_is_refused_naming_no_secret(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, secret_store: SecretStore
) -> None:
    import psycopg

    from tactile_rl.specs import default_registry_path

    monkeypatch.chdir(tmp_path)
    registry = tmp_path / "experiments.toml"
    registry.write_text(default_registry_path(None).read_text() + OTHER_SETTINGS)
    monkeypatch.setenv("TRL_EXPERIMENTS", str(registry))
    monkeypatch.setenv("TRL_DB", secret_store.url())
    monkeypatch.delenv("TRL_RUNS", raising=False)
    printed: list[str] = []

    def trl(*args: str) -> int:
        code = main(list(args))
        out, err = capsys.readouterr()
        printed.append(out + err)
        return code

    assert trl("run", "scratch", "--budget", "tiny", "--seeds", "2") == 0
    assert trl("run", "scratch-g98", "--budget", "tiny", "--seed", "0") == 0
    # Hand seed 1's run, and the other settings' run, seed 0's checkpoint (its record, digests
    # and all: it is a sound checkpoint, of another run), and let them resume from it.
    with psycopg.connect(host="127.0.0.1", port=secret_store.server.port, user="postgres",
                         dbname=secret_store.database, autocommit=True) as conn:
        ids: dict[str, int] = dict(conn.execute("SELECT experiment || '/' || seed, id FROM runs").fetchall())
        columns = [c for (c,) in conn.execute(
            "SELECT column_name FROM information_schema.columns WHERE table_name = 'artifacts'").fetchall()
            if c not in ("id", "run_id", "metric_mark")]
        assignments = ", ".join(f'"{c}" = src."{c}"' for c in columns)
        for victim in (ids["scratch/1"], ids["scratch-g98/0"]):
            conn.execute(
                f"UPDATE artifacts SET {assignments} FROM (SELECT * FROM artifacts WHERE run_id = %s "
                "AND kind = 'checkpoint' ORDER BY id DESC LIMIT 1) AS src "
                "WHERE artifacts.id = (SELECT max(id) FROM artifacts WHERE run_id = %s AND kind = 'checkpoint')",
                (ids["scratch/0"], victim))
            conn.execute("UPDATE runs SET status = 'interrupted' WHERE id = %s", (victim,))
    assert trl("run", "scratch", "--budget", "tiny", "--seeds", "2") == 1
    assert trl("run", "scratch-g98", "--budget", "tiny", "--seed", "0") == 1
    # Each refusal is one whole line (printed unwrapped where output is not a terminal,
    # whatever the length of the checkpoint's path in it).
    assert trl("show", str(ids["scratch/1"])) == 0
    assert re.search(r"^error: ValueError: checkpoint \S+ belongs to seed 0, this run is seed 1$",
                     printed[-1], re.MULTILINE), printed[-1]
    assert trl("show", str(ids["scratch-g98/0"])) == 0
    assert re.search(r"^error: ValueError: checkpoint \S+ was written with gamma = 0\.99, this run has 0\.98; "
                     r"run with the checkpoint's settings or start afresh \(--force\)$", printed[-1], re.MULTILINE), printed[-1]
    assert trl("status") == 0
    for text in printed:
        assert not contains(text, SENTINEL), text
    for path in (p for p in tmp_path.rglob("*") if p.is_file()):
        assert not contains(path, SENTINEL), f"{path} holds the password"
    assert not contains(secret_store.table_text(), SENTINEL)
