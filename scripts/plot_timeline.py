#!/usr/bin/python3
"""plot_timeline.py TRACE.json OUT.png [--frame F]: draws a Chrome trace written by
`tessera render --trace` as a Gantt chart like Figure 6 of Biedert et al. 2017: one row per
(rank, worker or I/O thread), tasks coloured by kind (load, prefetch, render, composite,
assemble), time in ms."""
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


if __name__ == "__main__":
    main()
