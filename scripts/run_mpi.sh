#!/usr/bin/env bash
# scripts/run_mpi.sh RANKS THREADS CONFIG [tessera render args...]
# Renders CONFIG with RANKS MPI ranks of THREADS worker threads each (runtime.threads) on this
# host, with the one-host Open MPI settings of scripts/env.sh (see docs/running.md). The binary
# and env.sh are found from the repository root; CONFIG and the other arguments are passed as
# given, so relative paths in them are relative to the current directory.
#   scripts/run_mpi.sh 2 1 configs/default.toml -o out/default.png --stats out/default.json
# TESSERA_LOG_LEVEL=debug passes --log-level.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
if [ $# -lt 3 ]; then
  echo "usage: $0 RANKS THREADS CONFIG [tessera render args...]" >&2
  exit 2
fi
ranks=$1 threads=$2 config=$3
shift 3
if ! [[ $ranks =~ ^[1-9][0-9]*$ ]]; then
  echo "$0: RANKS = '$ranks'; expected an integer >= 1" >&2
  exit 2
fi
if ! [[ $threads =~ ^[0-9]+$ ]]; then
  echo "$0: THREADS = '$threads'; expected an integer >= 0 (0 = the cores of the rank)" >&2
  exit 2
fi
bin="$root/build/cli/tessera"
if [ ! -x "$bin" ]; then
  echo "$0: $bin not found; build first (scripts/build.sh)" >&2
  exit 2
fi
source "$root/scripts/env.sh"
global=()
[ -n "${TESSERA_LOG_LEVEL:-}" ] && global=(--log-level "$TESSERA_LOG_LEVEL")
exec mpirun -np "$ranks" "$bin" "${global[@]}" render "$config" --set runtime.threads="$threads" "$@"
