#!/usr/bin/env bash
# Install trl with its test extras into .venv, then run ruff, mypy and the test suite.
# This is the README's test command; .ci/run calls exactly this.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
. .venv/bin/activate
python -m pip install -q -e ".[test]"
# Lint and types first: both are configured in pyproject.toml and must be clean.
python -m ruff check .
python -m mypy
python -m pytest "$@"
