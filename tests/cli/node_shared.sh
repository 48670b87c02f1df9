#!/usr/bin/env bash
# node_shared.sh TESSERA CONFIG OUTDIR NP [offline BOUND]: on one node, NP ranks holding every
# block (replication = NP) keep one copy of the blocks in shared memory
# (decomposition.node_shared_blocks): the frames are byte-identical to those of private copies,
# and the ranks' block memory adds up to one copy instead of NP. With `offline BOUND`: the blocks
# are read on demand under runtime.max_block_memory = BOUND, the ranks render blocks from each
# other's caches (BlockCache::share_node), and the frames are again those of private caches,
# with every rank's blocks within the bound.
set -euo pipefail
bin=$1 config=$2 out=$3 np=$4 mode=${5:-in-situ} bound=${6:-}
source "$(dirname "$0")/../../scripts/env.sh"
mkdir -p "$out"
extra=()
if [ "$mode" = offline ]; then
  extra=(--orbit 3 --set 'volume.mode="offline"' --set "runtime.max_block_memory=\"$bound\"")
else
  extra=(--orbit 2 --set decomposition.replication="$np")
fi
for share in true false; do
  rm -f "$out/${share}_"*.png "$out/$share.json"
  mpirun -np "$np" "$bin" render "$config" -o "$out/${share}_%d.png" --log-level debug \
    --stats "$out/$share.json" "${extra[@]}" --set decomposition.node_shared_blocks="$share" \
    2>"$out/$share.log" || { cat "$out/$share.log"; exit 1; }
done
if [ "$mode" = offline ]; then
  # The caches shared (rank 0's set-up line; the node's ranks share or fall back together), not
  # fallen back to private ones.
  grep -q "rank 0: block cache shared by the $np ranks of its node" "$out/true.log" ||
    { cat "$out/true.log"; echo "node_shared: the caches were not shared"; exit 1; }
  ! grep -q "block cache shared" "$out/false.log"
fi
frames=$(ls "$out"/true_*.png | wc -l)
for ((f = 0; f < frames; f++)); do cmp "$out/true_$f.png" "$out/false_$f.png"; done
python3 - "$out" "$np" "$mode" <<'PY'
import json, sys
out, np, mode = sys.argv[1], int(sys.argv[2]), sys.argv[3]
shared_run = json.load(open(f"{out}/true.json"))
private_run = json.load(open(f"{out}/false.json"))
if mode == "offline":
    bound = shared_run["config"]["runtime"]["max_block_memory"]
    for run in (shared_run, private_run):
        for r in run["ranks"]:
            assert 0 < r["peak_block_bytes"] <= bound, (r["rank"], r["peak_block_bytes"], bound)
    borrowed = sum(f["blocks_borrowed"] for f in shared_run["frames"])
    assert sum(f["blocks_borrowed"] for f in private_run["frames"]) == 0
    read = [sum(f["bytes_read"] for f in run["frames"]) for run in (shared_run, private_run)]
    print(f"node_shared: offline under {bound} B a rank: {borrowed} block uses from another "
          f"rank's cache; bytes read {read[0]} shared, {read[1]} private")
    sys.exit(0)
shared = sum(r["peak_block_bytes"] for r in shared_run["ranks"])
private = private_run["ranks"]
one_copy = max(r["peak_block_bytes"] for r in private)
total = sum(r["peak_block_bytes"] for r in private)
print(f"node_shared: block memory over {np} ranks {shared} B shared, {total} B private "
      f"(one copy {one_copy} B)")
# Shared: one copy in all (its regions are page-rounded, its ranges counted once more).
assert one_copy <= shared <= 1.02 * one_copy + 64 * 4096, (shared, one_copy)
assert total >= np * one_copy * 0.99, (total, one_copy)
PY
echo "node_shared: $mode, np $np, frames identical"
