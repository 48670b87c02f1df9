#!/usr/bin/env bash
# optimizations.sh TESSERA CONFIG OUTDIR LEVELS: frames with every optimization on, at np = 1 and
# np = 3, differ from the frame with all of them off (np = 1) by at most LEVELS 8-bit levels.
# Opacity culling stops a ray where its alpha reaches render.opacity_threshold (0.99 by default),
# so the reference without it stops rays there too (render.termination_alpha = 0.99): the
# optimizations then change the work, not where rays stop.
set -euo pipefail
bin=$1 config=$2 out=$3 levels=$4
source "$(dirname "$0")/../../scripts/env.sh"
mkdir -p "$out"
threshold=$(python3 -c "print(($levels + 0.5) / 255)")
off=(--set optimize.empty_blocks=false --set optimize.empty_space=false --set optimize.simd=false
     --set optimize.opacity_culling=false --set optimize.priority=false
     --set render.termination_alpha=0.99)
mpirun -np 1 "$bin" render "$config" -o "$out/off.png" --set runtime.threads=2 "${off[@]}"
for np in 1 3; do
  mpirun -np "$np" "$bin" render "$config" -o "$out/on_np$np.png" --set runtime.threads=1
  idiff -fail "$threshold" -warn "$threshold" "$out/off.png" "$out/on_np$np.png"
done
echo "optimizations: np 1 and 3 with all optimizations within $levels level(s) of all off"
