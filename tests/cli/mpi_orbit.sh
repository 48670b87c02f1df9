#!/usr/bin/env bash
# mpi_orbit.sh TESSERA CONFIG OUTDIR FRAMES LEVELS SHAPE... [-- EXTRA ARGS]
# Renders a FRAMES-frame orbit of CONFIG under mpirun for each SHAPE ("RANKSxTHREADS") and checks
# that every frame differs from the same frame of the first shape by at most LEVELS 8-bit levels
# per channel (idiff). The output rank writes each frame over the pages of an earlier one (and,
# one-sided, its peers put tiles into a window that still holds earlier frames): a pixel left
# over from another view shows here, where a single frame cannot show it.
set -euo pipefail
bin=$1 config=$2 out=$3 frames=$4 levels=$5
shift 5
shapes=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do shapes+=("$1"); shift; done
[ $# -gt 0 ] && shift
source "$(dirname "$0")/../../scripts/env.sh"
mkdir -p "$out"
threshold=$(python3 -c "print(($levels + 0.5) / 255)")
ref=""
for shape in "${shapes[@]}"; do
  ranks=${shape%x*} threads=${shape#*x}
  rm -f "$out/np${shape}_"*.png
  mpirun -np "$ranks" "$bin" render "$config" --orbit "$frames" -o "$out/np${shape}_%02d.png" \
    --set runtime.threads="$threads" "$@"
  for ((f = 0; f < frames; f++)); do
    image=$(printf '%s/np%s_%02d.png' "$out" "$shape" "$f")
    test -s "$image" || { echo "mpi_orbit: $image missing" >&2; exit 1; }
    if [ -n "$ref" ]; then
      idiff -fail "$threshold" -warn "$threshold" "$(printf '%s/np%s_%02d.png' "$out" "$ref" "$f")" "$image"
    fi
  done
  [ -z "$ref" ] && ref=$shape
done
echo "mpi_orbit: $frames frames of ${shapes[*]} within $levels level(s) of ${shapes[0]}"
