#!/usr/bin/env bash
# frame_time.sh CONFIG RUNS SHAPE... [-- ARGS]: the first frame's time (frames[0].seconds, the
# slowest rank's) over RUNS separate runs for each SHAPE "RANKSxTHREADS"; prints min / median /
# max as CSV. Each run is a fresh job, as a batch user would see it.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
config=$1 runs=$2
shift 2
shapes=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do shapes+=("$1"); shift; done
[ $# -gt 0 ] && shift
source "$root/scripts/env.sh"
echo "# commit $(git -C "$root" rev-parse --short HEAD), $(nproc) cores, $(basename "$config"), $runs runs"
echo "shape,min_s,median_s,max_s"
for shape in "${shapes[@]}"; do
  ranks=${shape%x*} threads=${shape#*x}
  times=()
  for _ in $(seq "$runs"); do
    stats=$(mktemp)
    mpirun -np "$ranks" "$root/build/cli/tessera" render "$config" --log-level warn \
      --set runtime.threads="$threads" --stats "$stats" "$@"
    times+=("$(python3 -c "import json,sys; print(json.load(open('$stats'))['frames'][0]['seconds'])")")
    rm -f "$stats"
  done
  python3 -c "import statistics,sys; t=sorted(map(float,sys.argv[2:])); print('%s,%.3f,%.3f,%.3f' % (sys.argv[1], t[0], statistics.median(t), t[-1]))" "$shape" "${times[@]}"
done
