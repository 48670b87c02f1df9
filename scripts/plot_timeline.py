#!/usr/bin/python3
"""plot_timeline.py TRACE.json OUT.png [--frame F]: draws a Chrome trace written by
`tessera render --trace` as a Gantt chart like Figure 6 of Biedert et al. 2017: one row per
(rank, worker or I/O thread), tasks coloured by kind (load, prefetch, render, composite,
assemble), time in ms. It also prints, per worker, its busy and idle time between the first
task's start and the last task's end (over all rows), and the idle share over all workers."""
import argparse
import collections
import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

COLOURS = {"load": "#8c8c8c", "prefetch": "#c7c7c7", "render": "#1f77b4", "composite": "#ff7f0e", "assemble": "#2ca02c",
           "generic": "#9467bd", "send": "#d62728", "receive": "#17becf"}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("trace")
    parser.add_argument("out")
    parser.add_argument("--frame", type=int, default=None, help="only this frame's tasks")
    args = parser.parse_args()
    all_events = json.load(open(args.trace))["traceEvents"]
    names = {(e["pid"], e["tid"]): e["args"]["name"] for e in all_events
             if e.get("ph") == "M" and e.get("name") == "thread_name"}
    events = [e for e in all_events if e.get("ph") == "X"]
    if args.frame is not None:
        events = [e for e in events if e["args"].get("frame") == args.frame]
    if not events:
        raise SystemExit(f"{args.trace}: no task events" + (f" for frame {args.frame}" if args.frame is not None else ""))
    t0 = min(e["ts"] for e in events)
    rows = sorted({(e["pid"], e["tid"]) for e in events})
    index = {row: i for i, row in enumerate(rows)}
    fig, ax = plt.subplots(figsize=(12, 0.5 * len(rows) + 1.5))
    bars = collections.defaultdict(list)
    for e in events:
        bars[(index[(e["pid"], e["tid"])], e["name"])].append(((e["ts"] - t0) / 1e3, max(e["dur"] / 1e3, 0.01)))
    for (row, kind), spans in bars.items():
        ax.broken_barh(spans, (row - 0.4, 0.8), facecolors=COLOURS.get(kind, "#444444"), linewidth=0)
    ax.set_yticks(range(len(rows)))
    ax.set_yticklabels([f"rank {p} {names.get((p, t), f'worker {t}')}" for p, t in rows])
    ax.invert_yaxis()
    ax.set_xlabel("time (ms)")
    title = "tasks per worker" + (f", frame {args.frame}" if args.frame is not None else "")
    ax.set_title(title)
    kinds = sorted({e["name"] for e in events})
    ax.legend(handles=[Patch(color=COLOURS.get(k, "#444444"), label=k) for k in kinds],
              loc="upper right", fontsize="small")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    report_idle(events, rows, names, t0)


def report_idle(events, rows, names, t0):
    """Prints each worker's busy and idle milliseconds over the span of the events shown. Idle
    splits into gaps (before the worker's last task ends: waiting for work that was still to
    come, such as rays from another rank) and the tail (after it: nothing left to do)."""
    end = max(e["ts"] + e["dur"] for e in events)
    span = (end - t0) / 1e3
    busy = collections.defaultdict(float)
    last = collections.defaultdict(float)
    for e in events:
        row = (e["pid"], e["tid"])
        busy[row] += e["dur"] / 1e3
        last[row] = max(last[row], e["ts"] + e["dur"])
    workers = [r for r in rows if names.get(r, "worker").startswith("worker")]
    for p, t in workers:
        b = busy[(p, t)]
        tail = (end - last[(p, t)]) / 1e3
        print(f"rank {p} {names.get((p, t), f'worker {t}')}: busy {b:.1f} ms, idle {span - b:.1f} ms "
              f"of {span:.1f} ms (gaps {span - b - tail:.1f}, tail {tail:.1f})")
    if workers:
        idle = sum(span - busy[r] for r in workers)
        print(f"workers idle {idle / (span * len(workers)) * 100:.1f} % of {len(workers)} x {span:.1f} ms")

if __name__ == "__main__":
    main()
