#!/usr/bin/env bash
# cpu_time.sh [CONFIG] [FRAMES]: total CPU time (user + sys of all ranks) of an orbit at np = 1
# with 2 threads and at np = 2 with 1 thread each (the same total threads), and the ratio of
# the least of three alternating runs each.
# Shows that waiting for packets does not burn cores (the target is a ratio <= 1.25).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
config=${1:-$root/configs/brain.toml}
frames=${2:-20}
source "$root/scripts/env.sh"
bin="$root/build/cli/tessera"
measure() {  # ranks threads -> "user+sys wall"
  /usr/bin/time -f "%U %S %e" -o /tmp/tessera_cpu.$$ \
    mpirun -np "$1" "$bin" render "$config" --orbit "$frames" --set runtime.threads="$2" \
    --log-level warn >/dev/null
  awk '{printf "%.2f %.2f\n", $1 + $2, $3}' /tmp/tessera_cpu.$$
}
# Three alternating rounds. This VM's host steals time unannounced, which the guest books as CPU
# time of whatever ran: a slow spell inflates one run by up to 30 %. The least CPU time of each
# shape is its cost with the least interference; the ratio compares those.
echo "commit,$(git -C "$root" rev-parse --short HEAD),machine,$(nproc) cores,config,$(basename "$config"),frames,$frames"
echo "round,shape,cpu_seconds,wall_seconds"
best1="" best2=""
for round in 1 2 3; do
  read -r cpu1 wall1 < <(measure 1 2)
  read -r cpu2 wall2 < <(measure 2 1)
  echo "$round,np1x2,$cpu1,$wall1"
  echo "$round,np2x1,$cpu2,$wall2"
  best1=$(python3 -c "print(min(x for x in ($cpu1, ${best1:-1e9})))")
  best2=$(python3 -c "print(min(x for x in ($cpu2, ${best2:-1e9})))")
done
echo "least,np1x2,$best1,"
echo "least,np2x1,$best2,"
python3 -c "print('ratio_np2_over_np1,%.3f' % ($best2 / $best1))"
