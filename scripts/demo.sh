#!/usr/bin/env bash
# The main job: installs what is missing, builds (Release) and renders the embedded default
# scene with 2 MPI ranks to out/default.png (statistics in out/default.json).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
"$root/scripts/install_deps.sh"
"$root/scripts/build.sh"
source "$root/scripts/env.sh"
mkdir -p "$root/out"
mpirun -np "${TESSERA_RANKS:-2}" "$root/build/cli/tessera" render "$root/configs/default.toml" \
  -o "$root/out/default.png" --stats "$root/out/default.json" --set runtime.threads=1 "$@"
echo "demo: wrote $root/out/default.png"
