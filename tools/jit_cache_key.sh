#!/usr/bin/env bash
# Prints the key of the numba cache for the tree at $1 (tools/env.sh: NUMBA_CACHE_DIR=.cache/numba/KEY).
# Numba's cache checks only the source file of a cached function, not the jitted helpers it calls
# from other files (plant/_kernels.py compiles plant/_rng.py in, controller/efeso.py the EFESO of
# controller/_kernel.py): after an edit or a pull a stale kernel would run without a word. The key
# is a digest of every Python file that uses numba, so any change to one of them starts a new cache.
# no pipefail: grep exits 1 for a batch of files without numba, which is not an error here
set -eu
root="${1%/}"
[ -d "$root/" ] || { echo "jit_cache_key.sh: no such directory: $1" >&2; exit 2; }
find "$root" \( -path "$root/.venv" -o -path "$root/.cache" -o -path "$root/.git" \) -prune -o -name '*.py' -print0 |
  xargs -0 grep -lZ -e '@njit' -e 'from numba' -e 'import numba' | sort -z | xargs -0r cat | sha256sum | cut -c1-16
