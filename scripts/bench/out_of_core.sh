#!/usr/bin/env bash
# out_of_core.sh [FRAMES] [BOUND]: the out-of-core orbit. Writes the 1024^3 procedural jet to
# data/jet1024.tsb once (tessera convert, ~2 min on 2 cores, 1.1 GiB), then renders an orbit of
# FRAMES (default 16) offline with runtime.max_block_memory = BOUND (default "256 MiB") per rank
# at np 1 (2 threads) and np 2 (1 thread each), and prints per rank: peak resident block bytes,
# peak RSS, the overhead between them, and the cache counts from --stats.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
frames=${1:-16}
bound=${2:-256 MiB}
source "$root/scripts/env.sh"
bin="$root/build/cli/tessera"
[ -x "$bin" ] || "$root/scripts/build.sh"
tsb="$root/data/jet1024.tsb"
if [ ! -s "$tsb" ]; then
  mkdir -p "$root/data"
  cat >"$root/data/jet1024_procedural.toml" <<'TOML'
[volume]
procedural = { dims = [1024, 1024, 1024] }
[transfer_function]
points = [[0, 0, 0, 0, 0], [255, 1, 1, 1, 1]]
[decomposition]
block_size = [128, 128, 128]
TOML
  "$bin" convert "$root/data/jet1024_procedural.toml" "$tsb"
fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
echo "out_of_core: $(git -C "$root" rev-parse --short HEAD), $(nproc) cores, $frames frames, bound $bound per rank"
for shape in 1x2 2x1; do
  np=${shape%x*} threads=${shape#*x}
  mpirun -np "$np" "$bin" render "$root/configs/jet1024.toml" --orbit "$frames" \
    --set runtime.threads="$threads" --set "runtime.max_block_memory=\"$bound\"" \
    --stats "$out/s.json" >"$out/log.txt" 2>&1 || { cat "$out/log.txt"; exit 1; }
  /usr/bin/python3 - "$out/s.json" "$shape" <<'PY'
import json, statistics, sys
s = json.load(open(sys.argv[1]))
f = s["frames"]
secs = [x["seconds"] for x in f]
tot = lambda k: sum(x[k] for x in f)
bound = s["config"]["runtime"]["max_block_memory"]
print(f"np x threads {sys.argv[2]}: {len(f)} frames, first {secs[0]:.3f} s, median {statistics.median(secs[1:] or secs):.3f} s; "
      f"blocks {s['blocks']['total']} ({s['blocks']['empty']} empty); hits {tot('cache_hits')}, misses {tot('cache_misses')}, "
      f"prefetched {tot('blocks_prefetched')}, evictions {tot('evictions')}, read {tot('bytes_read') / 2**20:.0f} MiB")
for r in s["ranks"]:
    peak, rss = r["peak_block_bytes"], r["peak_rss_bytes"]
    print(f"  rank {r['rank']}: peak resident blocks {peak / 2**20:.0f} MiB (bound {bound / 2**20:.0f} MiB), "
          f"peak RSS {rss / 2**20:.0f} MiB, RSS - bound {(rss - bound) / 2**20:+.0f} MiB")
    assert peak <= bound, "the bound did not hold"
PY
done
