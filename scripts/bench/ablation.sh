#!/usr/bin/env bash
# ablation.sh [CONFIG...]: each optimization switched off in turn (one run per row, a 3-frame
# orbit, 1 rank x all cores), printed as a Markdown table: median frame time, mean samples and
# render tasks run / cancelled per frame.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
bin="$root/build/cli/tessera"
configs=("$@")
[ ${#configs[@]} -gt 0 ] || configs=("$root/configs/brain.toml" "$root/configs/brain_opaque.toml")
rows=("all on:"
      "empty_blocks off:optimize.empty_blocks=false"
      "empty_space off:optimize.empty_space=false"
      "opacity_culling off:optimize.opacity_culling=false"
      "priority off:optimize.priority=false"
      "simd off:optimize.simd=false"
      "all off:optimize.empty_blocks=false optimize.empty_space=false optimize.opacity_culling=false optimize.priority=false optimize.simd=false")
echo "commit $(git -C "$root" rev-parse --short HEAD), $(nproc) cores, $(date -u +%F)"
for config in "${configs[@]}"; do
  echo
  echo "**$(basename "$config")**"
  echo
  echo "| optimizations | median frame (s) | samples / frame (M) | render tasks run | cancelled |"
  echo "| --- | ---: | ---: | ---: | ---: |"
  for row in "${rows[@]}"; do
    name=${row%%:*} sets=${row#*:}
    args=()
    for s in $sets; do args+=(--set "$s"); done
    stats=$(mktemp)
    "$bin" render "$config" --orbit 3 --log-level warn --stats "$stats" "${args[@]}"
    python3 - "$stats" "$name" <<'PY'
import json, statistics, sys
d = json.load(open(sys.argv[1]))
f = d["frames"]
print("| %s | %.3f | %.1f | %d | %d |" % (sys.argv[2], statistics.median(x["seconds"] for x in f),
      statistics.mean(x["samples"] for x in f) / 1e6, round(statistics.mean(x["render_tasks"] for x in f)),
      round(statistics.mean(x["render_tasks_cancelled"] for x in f))))
PY
    rm -f "$stats"
  done
done
