# Sourced by ./bench.sh and ./test.sh: creates or reuses the project's own virtual
# environment (.venv) with the locked versions, and keeps tool config inside the project.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"
# Rerun (and anything else XDG-aware) keeps its config inside the project, analytics off.
export XDG_CONFIG_HOME="$ROOT/.config"
# numba's cache, keyed by the contents of every file that uses numba (tools/jit_cache_key.sh says
# why); other keys go after a week unused
jit_key="$("$ROOT/tools/jit_cache_key.sh" "$ROOT")"
export NUMBA_CACHE_DIR="$ROOT/.cache/numba/$jit_key"
mkdir -p "$NUMBA_CACHE_DIR" && touch "$NUMBA_CACHE_DIR"  # its mtime: when this key was last used
find "$ROOT/.cache/numba" -mindepth 1 -maxdepth 1 -type d ! -name "$jit_key" -mtime +7 -exec rm -rf {} + || true
export PYTHONDONTWRITEBYTECODE=
stamp="$VENV/.installed-$(cat "$ROOT/pyproject.toml" "$ROOT/constraints.txt" | sha256sum | cut -c1-16)"
if [ ! -f "$stamp" ]; then
  echo "[setup] creating/updating $VENV (one-time, under a minute)" >&2
  [ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
  log="$ROOT/.cache/install.log"; mkdir -p "$ROOT/.cache"
  # uv (pinned in constraints.txt, bootstrapped by the venv's own pip) installs the locked set in
  # ~7 s where pip took ~36 s on an empty cache: the set-up is inside CI's 15 minutes
  if ! { "$VENV/bin/python" -m pip install -q --disable-pip-version-check -c "$ROOT/constraints.txt" uv &&
         "$VENV/bin/uv" pip install -q --python "$VENV/bin/python" -c "$ROOT/constraints.txt" \
           -e "$ROOT[dev]"; } >"$log" 2>&1; then
    cat "$log" >&2; echo "[setup] installation failed (log above, also in $log)" >&2; exit 1
  fi
  rm -f "$VENV"/.installed-*
  touch "$stamp"
fi
mkdir -p "$XDG_CONFIG_HOME" "$NUMBA_CACHE_DIR"
if [ ! -f "$XDG_CONFIG_HOME/.rerun-analytics-off" ]; then
  "$VENV/bin/rerun" analytics disable >/dev/null 2>&1 && touch "$XDG_CONFIG_HOME/.rerun-analytics-off" || true
fi
export PATH="$VENV/bin:$PATH"
