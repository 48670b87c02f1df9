#!/usr/bin/env bash
# time_series.sh GRAY_SCOTT TESSERA WORK: `tessera render --timesteps` (issue 18).
#  1. Three steps of the Gray-Scott example (cli/gray_scott --dump-step) as raw files named by a
#     printf step field render, one frame per step named by its step number, in-situ and offline
#     (the raw files, and .tsb copies with the next step read ahead) at np 1 and 2, with
#     identical frames; --stats has one entry per step, with its number.
#  2. A missing step, or one with other dims, is exit 2 naming the file, before any frame.
#  3. --timesteps without a step field in volume.path, and a bad A:B:S, are exit 2.
set -euo pipefail
gs=$1 bin=$2 work=$3
source "$(dirname "$0")/../../scripts/env.sh"
out="$work/time_series"
rm -rf "$out" && mkdir -p "$out"
fail() { echo "time_series.sh: $*"; exit 1; }
for step in 100 200 300; do
  mkdir -p "$out/d$step"
  mpirun -np 1 "$gs" --n 48 --steps "$step" --every 0 --dump-step "$step" --size 160x120 \
    --out "$out/d$step" >"$out/d$step.log" 2>&1 || { cat "$out/d$step.log"; fail "gray_scott failed"; }
  printf -v name "gs_%04d_48x48x48_float32.raw" "$step"
  mv "$out/d$step/v_48x48x48_float32.raw" "$out/$name"
  "$bin" convert "$out/$name" "$out/${name%.raw}.tsb" --block-size 16 >/dev/null 2>&1 ||
    fail "convert of step $step failed"
done
cmp -s "$out/gs_0100_48x48x48_float32.raw" "$out/gs_0300_48x48x48_float32.raw" &&
  fail "steps 100 and 300 are the same field"
# The dumped scene with the path replaced by the step pattern.
sed -e "s|^path = .*|path = \"gs_%04d_48x48x48_float32.raw\"|" "$out/d100/dump.toml" >"$out/series.toml"
sed -e "s|^path = .*|path = \"gs_%04d_48x48x48_float32.tsb\"\nmode = \"offline\"|" \
  -e "s|^block_size = .*|block_size = [16, 16, 16]|" "$out/d100/dump.toml" >"$out/series_tsb.toml"
grep -q "%04d" "$out/series.toml" || fail "no step field in series.toml"
render() {  # NAME NP CONFIG [ARGS...]
  local name=$1 np=$2 config=$3
  shift 3
  mpirun -np "$np" "$bin" render "$config" --timesteps 100:300:100 -o "$out/${name}_%04d.png" \
    --stats "$out/$name.json" --set decomposition.block_size=[16,16,16] "$@" >"$out/$name.log" 2>&1 ||
    { cat "$out/$name.log"; fail "$name failed"; }
}
render in_situ 1 "$out/series.toml"
render offline_raw 1 "$out/series.toml" --set volume.mode=\"offline\"
render offline_tsb 1 "$out/series_tsb.toml" --set 'runtime.max_block_memory="2 MiB"'
render offline_tsb_np2 2 "$out/series_tsb.toml"
render in_situ_np2 2 "$out/series.toml"
for step in 0100 0200 0300; do
  for other in offline_raw offline_tsb offline_tsb_np2 in_situ_np2; do
    idiff -fail 0 -warn 0 "$out/in_situ_$step.png" "$out/${other}_$step.png" >/dev/null ||
      fail "step $step: $other differs from in-situ"
  done
done
idiff -fail 0 -warn 0 "$out/in_situ_0100.png" "$out/in_situ_0300.png" >/dev/null &&
  fail "steps 100 and 300 rendered the same frame"
python3 - "$out" <<'PY'
import json, sys
for name in ("in_situ", "offline_tsb", "offline_tsb_np2"):
    s = json.load(open(f"{sys.argv[1]}/{name}.json"))
    steps = [f["timestep"] for f in s["frames"]]
    assert steps == [100, 200, 300], (name, steps)
    assert s["config"]["volume"]["path"].endswith("gs_%04d_48x48x48_float32.raw" if name == "in_situ"
                                                  else "gs_%04d_48x48x48_float32.tsb"), s["config"]["volume"]["path"]
PY
echo "time_series.sh: 3 steps, in-situ = offline (raw, tsb, np 1 and 2), one stats entry per step"
# A missing step and one of other dims: exit 2 naming the file, and no frame written.
expect_fail() {  # WHAT PATTERN ARGS...
  local what=$1 pattern=$2
  shift 2
  rm -f "$out"/bad_*.png
  set +e
  mpirun -np 2 "$bin" render "$out/series.toml" -o "$out/bad_%04d.png" "$@" >"$out/bad.log" 2>&1
  local rc=$?
  set -e
  [ "$rc" -eq 2 ] || { cat "$out/bad.log"; fail "$what: exit $rc, expected 2"; }
  grep -Eq -- "$pattern" "$out/bad.log" || { cat "$out/bad.log"; fail "$what: no message matching $pattern"; }
  ! ls "$out"/bad_*.png >/dev/null 2>&1 || fail "$what: a frame was written"
}
mv "$out/gs_0200_48x48x48_float32.raw" "$out/moved.raw"
expect_fail "missing step" "--timesteps 100:300:100: step 200: .*gs_0200_48x48x48_float32.raw" --timesteps 100:300:100
head -c $((40 * 48 * 48 * 4)) "$out/moved.raw" >"$out/gs_0200_48x48x48_float32.raw"
expect_fail "short step" "step 200: .*gs_0200_48x48x48_float32.raw" --timesteps 100:300:100
rm "$out/gs_0200_48x48x48_float32.raw"
sed -e "s|^path = .*|path = \"gs_%04d.raw\"\ntype = \"float32\"\ndims = [48, 48, 48]|" "$out/d100/dump.toml" >"$out/series_dims.toml"
cp "$out/gs_0100_48x48x48_float32.raw" "$out/gs_0100.raw"
head -c $((48 * 48 * 40 * 4)) "$out/moved.raw" >"$out/gs_0200.raw"
mpirun -np 1 "$bin" render "$out/series_dims.toml" --timesteps 100:200:100 >"$out/bad.log" 2>&1 && fail "short raw step accepted"
grep -q "gs_0200.raw" "$out/bad.log" || { cat "$out/bad.log"; fail "short raw step: file not named"; }
mv "$out/moved.raw" "$out/gs_0200_48x48x48_float32.raw"
# Other dims: step 200's .tsb made from a 48 x 48 x 40 field.
head -c $((48 * 48 * 40 * 4)) "$out/gs_0200_48x48x48_float32.raw" >"$out/v_48x48x40_float32.raw"
mv "$out/gs_0200_48x48x48_float32.tsb" "$out/good_0200.tsb"
"$bin" convert "$out/v_48x48x40_float32.raw" "$out/gs_0200_48x48x48_float32.tsb" --block-size 16 >/dev/null 2>&1
rm -f "$out"/bad_*.png
set +e
mpirun -np 2 "$bin" render "$out/series_tsb.toml" --timesteps 100:300:100 -o "$out/bad_%04d.png" >"$out/bad.log" 2>&1
rc=$?
set -e
[ "$rc" -eq 2 ] || { cat "$out/bad.log"; fail "other dims: exit $rc, expected 2"; }
grep -q "step 200: .*gs_0200_48x48x48_float32.tsb: 48 x 48 x 40 float32 voxels.*every step must have the same dims" "$out/bad.log" ||
  { cat "$out/bad.log"; fail "other dims: no message naming the file and the dims"; }
! ls "$out"/bad_*.png >/dev/null 2>&1 || fail "other dims: a frame was written"
mv "$out/good_0200.tsb" "$out/gs_0200_48x48x48_float32.tsb"
expect_fail "no step field" "has no time-step field" --timesteps 0:2 --set 'volume.path="'"$out"'/gs_0100_48x48x48_float32.raw"'
expect_fail "bad range" "--timesteps 5:1: A = 5 is after B = 1" --timesteps 5:1
expect_fail "zero stride" "--timesteps 1:5:0: S = 0" --timesteps 1:5:0
expect_fail "no --timesteps" "has a time-step field; render its steps with --timesteps"
echo "time_series.sh: missing and short steps, a path without a step field and bad ranges are exit 2"
