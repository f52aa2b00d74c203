#!/usr/bin/env bash
# Main job: a full bench session on the simulated plant (default), or any `bench` command:
#   ./bench.sh                 -> the default session (see README)
#   ./bench.sh run hover_smoke  -> any bench sub-command
#   relative paths (scenario files, --out) are the caller's: it runs in the caller's directory
source "$(dirname "$0")/tools/env.sh"
if [ "$#" -eq 0 ]; then
  exec bench session
fi
exec bench "$@"
