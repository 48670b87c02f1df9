#!/usr/bin/env bash
# mpi_ranks.sh TESSERA CONFIG OUTDIR LEVELS SHAPE... [-- EXTRA ARGS]
# Renders CONFIG under mpirun for each SHAPE ("RANKSxTHREADS", e.g. 1x1 2x1 3x1 4x1 2x2 7x1) and
# checks that every frame differs from the first shape's by at most LEVELS 8-bit levels per
# channel (idiff). Each run must exit 0 within the ctest timeout.
# With FRAMES=N in the environment it renders an N-frame orbit and compares every frame with the
# same frame of the first shape: the output rank writes each frame over the pages of an earlier
# one (and, one-sided, its peers put tiles into a window that still holds earlier frames), so a
# pixel left over from another view shows there, where a single frame cannot show it.
set -euo pipefail
bin=$1 config=$2 out=$3 levels=$4
shift 4
frames=${FRAMES:-}
shapes=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do shapes+=("$1"); shift; done
[ $# -gt 0 ] && shift
source "$(dirname "$0")/../../scripts/env.sh"
mkdir -p "$out"
threshold=$(python3 -c "print(($levels + 0.5) / 255)")
# The image of frame $2 of shape $1 (no frame number without FRAMES).
image() {
  if [ -z "$frames" ]; then echo "$out/np$1.png"; else printf '%s/np%s_%02d.png' "$out" "$1" "$2"; fi
}
ref=""
for shape in "${shapes[@]}"; do
  ranks=${shape%x*} threads=${shape#*x}
  rm -f "$out/np${shape}"*.png
  if [ -z "$frames" ]; then
    mpirun -np "$ranks" "$bin" render "$config" -o "$(image "$shape")" --set runtime.threads="$threads" "$@"
  else
    mpirun -np "$ranks" "$bin" render "$config" --orbit "$frames" -o "$out/np${shape}_%02d.png" \
      --set runtime.threads="$threads" "$@"
  fi
  for ((f = 0; f < ${frames:-1}; f++)); do
    test -s "$(image "$shape" "$f")" || { echo "mpi_ranks: $(image "$shape" "$f") missing" >&2; exit 1; }
    if [ -n "$ref" ]; then
      idiff -fail "$threshold" -warn "$threshold" "$(image "$ref" "$f")" "$(image "$shape" "$f")"
    fi
  done
  [ -z "$ref" ] && ref=$shape
done
echo "mpi_ranks: ${frames:-1} frame(s) of ${shapes[*]} within $levels level(s) of ${shapes[0]}"
