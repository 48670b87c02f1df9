#!/usr/bin/env bash
# gray_scott.sh GRAY_SCOTT TESSERA WORK: the in-situ example (cli/gray_scott).
#  1. Its frames at mpirun -np 2 (2 blocks per rank) and -np 4 equal those at -np 1 within one
#     8-bit level, and render_async gives exactly the frames of render.
#  2. A frame rendered through the API from the simulation's memory equals, exactly, the frame
#     the tessera CLI renders from the same field written to disk (raw) with the same scene.
set -euo pipefail
gs=$1 bin=$2 work=$3
source "$(dirname "$0")/../../scripts/env.sh"
out="$work/gray_scott"
rm -rf "$out" && mkdir -p "$out"
run() {  # run NAME NP ARGS...
  local name=$1 np=$2
  shift 2
  mkdir -p "$out/$name"
  mpirun -np "$np" "$gs" --n 64 --steps 600 --every 200 --size 200x150 --out "$out/$name" "$@" >"$out/$name.log" 2>&1 ||
    { cat "$out/$name.log"; echo "gray_scott.sh: $name failed"; exit 1; }
}
run np1 1
run np2 2 --blocks-per-rank 2
run np4 4
run np2_async 2 --blocks-per-rank 2 --async
one=$(python3 -c "print(1.5 / 255)")
for f in 0001 0002 0003; do
  for other in np2 np4; do
    idiff -fail "$one" -warn "$one" "$out/np1/frame_$f.png" "$out/$other/frame_$f.png" >/dev/null ||
      { echo "gray_scott.sh: frame $f at $other differs from np 1 by more than one level"; exit 1; }
  done
  idiff -fail 0 -warn 0 "$out/np2/frame_$f.png" "$out/np2_async/frame_$f.png" >/dev/null ||
    { echo "gray_scott.sh: frame $f of render_async differs from render"; exit 1; }
done
echo "gray_scott.sh: frames at np 2 and 4 within one level of np 1; render_async = render"
# The API's frame against the CLI's on the dumped field.
for np in 1 2; do
  rm -rf "$out/dump" && mkdir -p "$out/dump"
  mpirun -np "$np" "$gs" --n 64 --steps 300 --every 0 --dump-step 300 --size 200x150 --out "$out/dump" \
    >"$out/dump.log" 2>&1 || { cat "$out/dump.log"; exit 1; }
  "$bin" render "$out/dump/dump.toml" -o "$out/dump/cli.exr" >"$out/cli.log" 2>&1 || { cat "$out/cli.log"; exit 1; }
  idiff -fail 0 -warn 0 "$out/dump/dump.exr" "$out/dump/cli.exr" >/dev/null ||
    { idiff "$out/dump/dump.exr" "$out/dump/cli.exr"; echo "gray_scott.sh: np $np: API frame != CLI frame"; exit 1; }
done
echo "gray_scott.sh: the API's frame from memory equals the CLI's frame from the file, at np 1 and 2"
