#!/usr/bin/env bash
# The whole test suite (what CI runs): lint, format check, type check, pytest.
source "$(dirname "$0")/tools/env.sh"
cd "$ROOT"
echo "[test] ruff check";   ruff check .
echo "[test] ruff format --check"; ruff format --check .
echo "[test] mypy";         mypy bus specs controller plant metrics scenarios flight gimbal_rig dashboards sides targets nodes bench
if [ "$#" -eq 0 ]; then  # the whole suite: compile the jitted kernels once, not in every process at once
  echo "[test] numba kernels (tools/warm_jit.py)"
  python tools/warm_jit.py
fi
echo "[test] pytest"
python -m pytest -n "${BENCH_TEST_WORKERS:-2}" --dist loadgroup --durations=20 "$@"
if [ "$#" -eq 0 ]; then  # the whole suite: also every README command line, as written, alone
  echo "[test] README commands (tools/readme_commands.py)"
  python tools/readme_commands.py
fi
