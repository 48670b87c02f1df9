#!/usr/bin/env bash
# formats.sh TESSERA WRITE_VOLUME WORK NAME: offline frames equal in-situ frames, exactly, for raw,
# bricked, NRRD (attached, detached, gzip), NIfTI (.nii, .nii.gz) and HDF5 copies of one volume.
# NAME is "jet" (the procedural volume, written to disk by `tessera convert IN OUT.raw`) or
# "brain" (data/ch2better_301x370x316_uint8.raw, from scripts/fetch_brain.sh). Images are EXR
# (float) compared with idiff -fail 0: any difference in any pixel fails.
set -euo pipefail
bin=$1 writer=$2 work=$3 name=$4
root=$(cd "$(dirname "$0")/../.." && pwd)
source "$root/scripts/env.sh"
out="$work/formats_$name"
rm -rf "$out" && mkdir -p "$out"
if [ "$name" = jet ]; then
  dims=(72 64 80) type=uint16 spacing="1,1,1"
  cat >"$out/jet.toml" <<TOML
[volume]
procedural = { dims = [72, 64, 80], type = "uint16" }
[transfer_function]
points = [[0, 0, 0, 1, 0], [3000, 0, 0.5, 1, 0.02], [65535, 1, 0.5, 0, 0.6]]
TOML
  "$bin" convert "$out/jet.toml" "$out/jet_72x64x80_uint16.raw"
  raw="$out/jet_72x64x80_uint16.raw"
  tf='points = [[0, 0, 0, 1, 0], [3000, 0, 0.5, 1, 0.02], [65535, 1, 0.5, 0, 0.6]]'
  image='width = 160
height = 120'
  camera='fov_deg = 35'
  blocks='block_size = [24, 24, 24]'
  bound="256 KiB"  # 8 of the 36 blocks
else
  raw="$root/data/ch2better_301x370x316_uint8.raw"
  [ -s "$raw" ] || { echo "formats.sh: $raw missing (run scripts/fetch_brain.sh)"; exit 1; }
  dims=(301 370 316) type=uint8 spacing="0.5,0.5,0.5"
  tf="file = \"$root/configs/tf_brain.json\"
unit_distance = 0.5"
  image='width = 320
height = 180'
  camera='fov_deg = 30'
  blocks='block_size = [64, 64, 64]'
  bound="6 MiB"  # 21 of the 150 blocks
fi
# One config per copy: the same scene, only [volume] differs.
config() {  # config NAME VOLUME_LINES...
  local file="$out/$1.toml"
  shift
  {
    echo "[volume]"
    printf '%s\n' "$@"
    printf '[transfer_function]\n%s\n[camera]\n%s\n[image]\n%s\n[decomposition]\n%s\ntile_size = [40, 30]\n' \
      "$tf" "$camera" "$image" "$blocks"
  } >"$file"
  echo "$file"
}
raw_spacing="spacing = [${spacing//,/, }]"
ref=$(config raw "path = \"$raw\"" "$raw_spacing")
"$bin" render "$ref" --orbit 2 --set camera.orbit.elevation_deg=25 -o "$out/ref_%d.exr"
copies=()
for ext in nrrd gz.nrrd nhdr nii nii.gz h5; do
  "$writer" "$raw" "${dims[@]}" "$type" "$out/copy.$ext" "--spacing=$spacing"
  copies+=("$out/copy.$ext")
done
"$bin" convert "$ref" "$out/copy.tsb"
copies+=("$out/copy.tsb")
checked=0
for copy in "$raw" "${copies[@]}"; do
  lines=("path = \"$copy\"")
  [ "$copy" = "$raw" ] && lines+=("$raw_spacing")
  case "$copy" in *.h5) lines+=('dataset = "/volume"') ;; esac
  for mode in in-situ offline; do
    cfg=$(config "check" "${lines[@]}" "mode = \"$mode\"")
    for np in 1 2; do
      # Offline at np 2 with a bound of a few blocks: evictions, reloads, prefetch, same pixels.
      extra=()
      [ "$mode" = offline ] && [ "$np" = 2 ] && extra=(--set "runtime.max_block_memory=\"$bound\"")
      rm -f "$out"/got_*.exr
      mpirun -np "$np" "$bin" render "$cfg" --orbit 2 --set camera.orbit.elevation_deg=25 \
        -o "$out/got_%d.exr" "${extra[@]}" --stats "$out/stats.json" >"$out/log.txt" 2>&1 ||
        { cat "$out/log.txt"; echo "formats.sh: $copy $mode np $np failed"; exit 1; }
      for f in 0 1; do
        idiff -fail 0 -warn 0 "$out/ref_$f.exr" "$out/got_$f.exr" >/dev/null ||
          { echo "formats.sh: $copy ($mode, np $np) frame $f differs from the in-situ raw frame"; exit 1; }
      done
      if [ ${#extra[@]} -gt 0 ]; then
        # The bound was exercised (blocks evicted and read again) and held.
        /usr/bin/python3 - "$out/stats.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
bound = s["config"]["runtime"]["max_block_memory"]
evictions = sum(f["evictions"] for f in s["frames"])
peak = max(r["peak_block_bytes"] for r in s["ranks"])
assert evictions > 0, "no block was evicted: the bound did not bind"
assert 0 < peak <= bound, f"peak resident blocks {peak} bytes over the bound {bound}"
PY
      fi
      checked=$((checked + 1))
    done
  done
  echo "formats.sh: $(basename "$copy"): in-situ and offline, np 1 and 2, frames equal the raw in-situ frames"
done
echo "formats.sh: $name: $checked runs, every frame identical"
