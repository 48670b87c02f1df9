#!/usr/bin/env bash
# offline_first_frame.sh [CONFIG] [REPEATS]: time to the first frame, in-situ (load every block,
# then render) against offline (load tasks interleaved with rendering), on the same data, with
# the page cache dropped before every run (needs root; otherwise says so and runs warm).
# CONFIG (default configs/brain.toml) names a volume file; its bricked copy is written to data/
# once by `tessera convert`, and both modes read that copy. Prints per repeat: in-situ load +
# frame = total vs offline first frame (+ its set-up: the range exchange).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
config=${1:-$root/configs/brain.toml}
repeats=${2:-3}
source "$root/scripts/env.sh"
bin="$root/build/cli/tessera"
[ -x "$bin" ] || "$root/scripts/build.sh"
name=$(basename "$config" .toml)
tsb="$root/data/${name}_first_frame.tsb"
given=$(sed -n 's/^path *= *"\(.*\.tsb\)"/\1/p' "$config" | head -1)
if [ -n "$given" ]; then
  tsb=$(cd "$(dirname "$config")" && realpath "$given")  # already bricked: read it as it is
else
  [ -s "$tsb" ] || "$bin" convert "$config" "$tsb" >/dev/null 2>&1
fi
# The same scene reading the same bricked file, in-situ and offline: [volume] replaced.
for mode in in-situ offline; do
  /usr/bin/python3 - "$config" "$tsb" "$root/data/${name}_first_frame_$mode.toml" "$mode" <<'PY'
import os, re, sys
src, tsb, dst, mode = sys.argv[1:]
text = open(src).read()
base = os.path.dirname(os.path.abspath(src))
text = re.sub(r'(file\s*=\s*")([^"/][^"]*)"', lambda m: m.group(1) + os.path.join(base, m.group(2)) + '"', text)
text = re.sub(r'\[volume\].*?(?=\n\[)', f'[volume]\npath = "{tsb}"\nmode = "{mode}"', text, count=1, flags=re.S)
text = re.sub(r'\nmax_block_memory\s*=.*', '', text)  # both modes unbounded: the same work
open(dst, "w").write(text)
PY
done
drop() {
  sync
  if [ -w /proc/sys/vm/drop_caches ]; then echo 3 >/proc/sys/vm/drop_caches; else cold=no; fi
}
cold=yes
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
echo "offline_first_frame: $(git -C "$root" rev-parse --short HEAD), $(nproc) cores, $config"
for i in $(seq "$repeats"); do
  drop
  "$bin" render "$root/data/${name}_first_frame_in-situ.toml" --stats "$out/in.json" >/dev/null 2>&1
  drop
  "$bin" render "$root/data/${name}_first_frame_offline.toml" --stats "$out/off.json" >/dev/null 2>&1
  /usr/bin/python3 - "$out/in.json" "$out/off.json" <<'PY'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:])
load, frame = a["ranks"][0]["load_seconds"], a["frames"][0]["seconds"]
off, pre = b["frames"][0]["seconds"], b["ranks"][0]["load_seconds"]
print(f"in-situ load {load:.3f} s + frame {frame:.3f} s = {load + frame:.3f} s; "
      f"offline first frame {off:.3f} s (+ {pre:.3f} s set-up) = {off + pre:.3f} s; ratio {(off + pre) / (load + frame):.2f}")
open(sys.argv[1] + ".csv", "a").write(f"{load + frame},{off + pre}\n")
PY
  cat "$out/in.json.csv" >>"$out/all.csv"
  rm "$out/in.json.csv"
done
/usr/bin/python3 - "$out/all.csv" <<'PY'
import statistics, sys
rows = [tuple(map(float, l.split(","))) for l in open(sys.argv[1])]
a, b = statistics.median(r[0] for r in rows), statistics.median(r[1] for r in rows)
print(f"median of {len(rows)}: in-situ load + frame {a:.3f} s, offline first frame {b:.3f} s, ratio {b / a:.2f}")
PY
[ "$cold" = yes ] && echo "page cache dropped before every run" || echo "page cache NOT dropped (not root): warm runs"
