#!/usr/bin/env bash
# The whole test suite (what CI runs): lint, format check, type check, pytest.
source "$(dirname "$0")/tools/env.sh"
cd "$ROOT"
echo "[test] ruff check";   ruff check .
echo "[test] ruff format --check"; ruff format --check .
echo "[test] mypy";         mypy bus specs controller plant metrics scenarios flight gimbal_rig dashboards sides targets nodes bench
echo "[test] pytest"
exec python -m pytest -n "${BENCH_TEST_WORKERS:-2}" "$@"
