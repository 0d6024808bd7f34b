"""Output that says what happened and nothing else (issue 30 part 6): PyBullet's build-time
line silenced, a scheme-less --db's password masked, an empty registry named."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tactile_rl.cli import main


def trl(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_importing_the_curricula_envs_prints_nothing_on_stderr() -> None:
    # A fresh interpreter: PyBullet prints its line once, when it is first imported.
    code = "import tactile_rl.families.curricula.env, pybullet; print(pybullet.isNumpyEnabled() in (0, 1))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "True\n"
    assert "pybullet build time" not in proc.stderr
    assert proc.stderr == ""


@pytest.mark.parametrize(("db", "shown"), [
    ("u:SECRET@host", "u:***@host"),
    ("u:SECRET@host/db?password=OTHER", "u:***@host/db?password=***"),
])
def test_a_scheme_less_db_with_a_password_is_masked(capsys: pytest.CaptureFixture[str], db: str, shown: str) -> None:
    code, out, err = trl(capsys, "--db", db, "status")
    assert code == 2
    assert err == f"error: --db {shown!r} is not a database URL; use e.g. sqlite:///results.db\n"
    assert "SECRET" not in out + err and "OTHER" not in out + err


def test_an_empty_registry_says_so_naming_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    registry = tmp_path / "empty.toml"
    registry.write_text("schema = 1\n")
    code, out, err = trl(capsys, "--experiments", str(registry), "run", "Q", "--budget", "tiny")
    assert code == 2 and out == ""
    assert err == (f"error: unknown experiment or group 'Q': the registry {registry} holds no experiments; "
                   "add [[experiments]] to it, or give another with --experiments (TRL_EXPERIMENTS)\n")
