#!/usr/bin/env bash
# Install everything the tests need, then run ruff, mypy and the test suite.
# This is the README's test command; .ci/run calls exactly this.
#
# Besides the Python packages (.venv, the [test] extra: pytest, ruff, mypy, psycopg, Ray,
# tensorboard (the export's writer and reader) and moto[server], the S3 endpoint the
# run-storage tests start), the store's tests need a
# PostgreSQL 15 server's binaries (initdb, pg_ctl under `pg_config --bindir`): installed from
# Debian's postgresql-15 where apt-get can, otherwise this stops and says what to install.
# The `trl report html` browser test opens the pages in headless Chromium: installed from
# Debian's chromium where apt-get can (as root); elsewhere that one test skips, saying so.
set -euo pipefail
cd "$(dirname "$0")/.."
bindir="$(pg_config --bindir 2>/dev/null || true)"
if [ ! -x "${bindir:-/nonexistent}/initdb" ] && [ ! -x /usr/lib/postgresql/15/bin/initdb ]; then
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    echo "installing the PostgreSQL 15 server for the store tests (Debian's postgresql-15)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq postgresql-15 >/dev/null
  else
    echo "error: the store tests need a PostgreSQL 15 server (initdb, pg_ctl): install Debian's postgresql-15 (apt-get install postgresql-15, as root) or your system's PostgreSQL 15 server package, then run this again" >&2
    exit 2
  fi
fi
if ! command -v chromium >/dev/null 2>&1 && ! command -v chromium-browser >/dev/null 2>&1; then
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    echo "installing headless Chromium for the report pages' browser test (Debian's chromium)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq chromium >/dev/null
  else
    echo "note: no chromium: the report pages' browser test will skip (install Debian's chromium, as root, to run it)"
  fi
fi
python3 -m venv .venv
. .venv/bin/activate
python -m pip install -q -e ".[test]"
# Lint and types first: both are configured in pyproject.toml and must be clean.
python -m ruff check .
python -m mypy
python -m pytest "$@"
