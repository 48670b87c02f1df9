#!/usr/bin/env bash
# trace.sh TESSERA CONFIG OUTDIR: renders CONFIG at mpirun -np 2 with --trace and checks the
# Chrome trace: its times' origin on the steady clock, within the run; per rank a process with
# lanes "worker k" and "progress"; every task on a worker lane; the progress lane holds only
# sends and receives, one at a time, each naming a peer rank other than its own and the bytes it
# moved; both ranks sent and received; and the bytes of the progress lane's sends add up to at
# most what the rank's statistics say it sent; the workers' CPU time (busy_cpu_seconds) is there
# and at most the frames' time; and the ranks' sent and received bytes and packets add up.
set -euo pipefail
bin=$1 config=$2 out=$3
source "$(dirname "$0")/../../scripts/env.sh"
mkdir -p "$out"
rm -f "$out/trace.json" "$out/stats.json"
before_ns=$(python3 -c 'import time; print(time.clock_gettime_ns(time.CLOCK_MONOTONIC))')
mpirun -np 2 "$bin" render "$config" --set runtime.threads=1 --set image.width=480 --set image.height=270 \
  --orbit 2 --trace "$out/trace.json" --stats "$out/stats.json" -o "$out/frame_%d.png"
python3 - "$out/trace.json" "$out/stats.json" "$before_ns" <<'PY'
import json, sys, time
doc = json.load(open(sys.argv[1]))
events = doc["traceEvents"]
# The times' origin is on this host's CLOCK_MONOTONIC, within the run.
origin = doc["otherData"]["origin_ns"]
assert doc["otherData"]["clock"] == "CLOCK_MONOTONIC", doc["otherData"]
assert int(sys.argv[3]) < origin < time.clock_gettime_ns(time.CLOCK_MONOTONIC), (sys.argv[3], origin)
stats = json.load(open(sys.argv[2]))
names = {(e["pid"], e["tid"]): e["args"]["name"] for e in events if e["ph"] == "M" and e["name"] == "thread_name"}
for rank in (0, 1):
    lanes = {n: tid for (pid, tid), n in names.items() if pid == rank}
    assert "worker 0" in lanes and "progress" in lanes, (rank, lanes)
    spans = [e for e in events if e["ph"] == "X" and e["pid"] == rank]
    progress = sorted((e for e in spans if e["tid"] == lanes["progress"]), key=lambda e: e["ts"])
    others = [e for e in spans if e["tid"] != lanes["progress"]]
    assert all(e["name"] in ("send", "receive") for e in progress), {e["name"] for e in progress}
    assert not any(e["name"] in ("send", "receive") for e in others)
    for e in progress:
        assert e["args"]["peer"] == 1 - rank and e["args"]["bytes"] > 0 and e["args"]["frame"] >= 0, e
    for a, b in zip(progress, progress[1:]):
        assert a["ts"] + a["dur"] <= b["ts"] + 1e-3, ("overlap on one thread", a, b)
    sends = [e for e in progress if e["name"] == "send"]
    receives = [e for e in progress if e["name"] == "receive"]
    assert sends and receives, (rank, len(sends), len(receives))
    sent = sum(e["args"]["bytes"] for e in sends)
    assert 0 < sent <= stats["ranks"][rank]["bytes_sent"], (sent, stats["ranks"][rank]["bytes_sent"])
    print(f"rank {rank}: {len(sends)} sends ({sent} bytes), {len(receives)} receives on the progress lane")
# The workers' CPU time in the frames is there, per frame and per rank, and at most the frames'
# wall time (one worker per rank).
for rank, r in enumerate(stats["ranks"]):
    assert 0 < r["busy_cpu_seconds"] <= sum(f["seconds"] for f in stats["frames"]), (rank, r)
for f in stats["frames"]:
    assert len(f["busy_cpu_seconds"]) == 2, f
    assert all(0 < cpu <= f["seconds"] for cpu in f["busy_cpu_seconds"]), f
# Every byte sent in the frames was received, and each side counted it.
ranks = stats["ranks"]
for key, other in (("bytes_sent", "bytes_received"), ("packets_sent", "packets_received")):
    assert sum(r[key] for r in ranks) == sum(r[other] for r in ranks), [(r[key], r[other]) for r in ranks]
PY
