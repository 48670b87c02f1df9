#!/usr/bin/env python3
"""check_priority.py TRACE.json: per rank and frame, how far the order in which render tasks
started departs from their priority keys (recorded in the trace; with optimize.priority the key
is the tile's place in the frame's schedule, the same on every rank). Prints the number of render
tasks that ran (cancelled ones are skipped) and how many started after a task with a larger key
had already started (inversions). A render task is ready only once its tile's rays have reached
it, so an inversion is either a tile whose rays came late from another rank or a scheduler that
does not honour the key. At np 1 only the latter remain: there should be none, but for two
workers that take tasks in the same microsecond and record them in either order."""
import collections, json, sys

def main(path):
    events = [e for e in json.load(open(path))["traceEvents"]
              if e.get("ph") == "X" and e["name"] == "render" and "priority" in e["args"]
              and not e["args"].get("cancelled")]
    groups = collections.defaultdict(list)
    for e in events:
        groups[(e["pid"], e["args"]["frame"])].append(e)
    print("rank,frame,render_tasks,inversions")
    total = inversions_total = 0
    for (rank, frame), es in sorted(groups.items()):
        es.sort(key=lambda e: e["ts"])
        highest = -1
        inversions = 0
        for e in es:
            key = e["args"]["priority"]
            if key < highest:
                inversions += 1
            highest = max(highest, key)
        total += len(es)
        inversions_total += inversions
        print(f"{rank},{frame},{len(es)},{inversions}")
    print(f"# {inversions_total} of {total} render tasks started after one with a larger key")

if __name__ == "__main__":
    main(sys.argv[1])
