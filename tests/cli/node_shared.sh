#!/usr/bin/env bash
# node_shared.sh TESSERA CONFIG OUTDIR NP: on one node, NP ranks holding every block (replication
# = NP) keep one copy of the blocks in shared memory (decomposition.node_shared_blocks): the
# frames are byte-identical to those of private copies, and the ranks' block memory adds up to
# one copy instead of NP.
set -euo pipefail
bin=$1 config=$2 out=$3 np=$4
source "$(dirname "$0")/../../scripts/env.sh"
mkdir -p "$out"
for share in true false; do
  rm -f "$out/${share}_"*.png "$out/$share.json"
  mpirun -np "$np" "$bin" render "$config" --orbit 2 -o "$out/${share}_%d.png" \
    --stats "$out/$share.json" --set decomposition.replication="$np" \
    --set decomposition.node_shared_blocks="$share"
done
for f in 0 1; do cmp "$out/true_$f.png" "$out/false_$f.png"; done
python3 - "$out" "$np" <<'PY'
import json, sys
out, np = sys.argv[1], int(sys.argv[2])
shared = sum(r["peak_block_bytes"] for r in json.load(open(f"{out}/true.json"))["ranks"])
private = json.load(open(f"{out}/false.json"))["ranks"]
one_copy = max(r["peak_block_bytes"] for r in private)
total = sum(r["peak_block_bytes"] for r in private)
print(f"node_shared: block memory over {np} ranks {shared} B shared, {total} B private "
      f"(one copy {one_copy} B)")
# Shared: one copy in all (its regions are page-rounded, its ranges counted once more).
assert one_copy <= shared <= 1.02 * one_copy + 64 * 4096, (shared, one_copy)
assert total >= np * one_copy * 0.99, (total, one_copy)
PY
echo "node_shared: np $np frames identical, one copy of the blocks"
