#!/usr/bin/env bash
# mpi_ranks.sh TESSERA CONFIG OUTDIR LEVELS SHAPE... [-- EXTRA ARGS]
# Renders CONFIG under mpirun for each SHAPE ("RANKSxTHREADS", e.g. 1x1 2x1 3x1 4x1 2x2 7x1) and
# checks that every frame differs from the first shape's by at most LEVELS 8-bit levels per
# channel (idiff). Each run must exit 0 within the ctest timeout.
set -euo pipefail
bin=$1 config=$2 out=$3 levels=$4
shift 4
shapes=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do shapes+=("$1"); shift; done
[ $# -gt 0 ] && shift
source "$(dirname "$0")/../../scripts/env.sh"
mkdir -p "$out"
threshold=$(python3 -c "print(($levels + 0.5) / 255)")
ref=""
for shape in "${shapes[@]}"; do
  ranks=${shape%x*} threads=${shape#*x}
  image="$out/np${ranks}x${threads}.png"
  rm -f "$image"
  mpirun -np "$ranks" "$bin" render "$config" -o "$image" --set runtime.threads="$threads" "$@"
  if [ -z "$ref" ]; then
    ref=$image
  else
    idiff -fail "$threshold" -warn "$threshold" "$ref" "$image"
  fi
done
echo "mpi_ranks: ${shapes[*]} within $levels level(s) of ${shapes[0]}"
