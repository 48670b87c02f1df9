#!/usr/bin/env bash
# slurm_cluster.sh ROOT TESSERA WORK: scripts/slurm/tessera.sbatch under a real single-node Slurm
# (Debian 12's slurmctld + slurmd 22.05 and munge), started here in WORK on private ports and
# sockets and stopped at the end (also on failure). Submits the script as its header says
# (sbatch, from the repository root, CONFIG/OUT/TESSERA in the environment) with two tasks:
#   1. a 3-frame orbit: the job must succeed, with every frame and the stats file (3 frames);
#   2. the same with rank 1 throwing before frame 1 (TESSERA_FAULT_RANK/FRAME): the job must
#      fail (sbatch --wait exit != 0, JobState FAILED) and its output name rank 1.
# Exits 77 (skipped) if Slurm or munge is not installed (scripts/install_deps.sh installs both).
set -euo pipefail
root=$1 bin=$2 work=$3/slurm_cluster
for tool in slurmctld slurmd munged sbatch scontrol sinfo; do
  command -v "$tool" >/dev/null || { echo "slurm_cluster.sh: $tool not installed; skipped"; exit 77; }
done
[ "$(nproc)" -ge 2 ] || { echo "slurm_cluster.sh: one CPU; the 2-task jobs need 2; skipped"; exit 77; }
# An outer Slurm job's variables (CI under Slurm) must not reach the inner sbatch and srun.
while read -r v; do unset "$v"; done < <(env | sed -n 's/^\(SLURM_[A-Z_]*\|SBATCH_[A-Z_]*\|SRUN_[A-Z_]*\)=.*/\1/p')
rm -rf "$work" && mkdir -p "$work"/{munge,state,spool,log,out,out_fail}
chmod 700 "$work/munge"
pids=()
cleanup() {
  # Jobs first (a timed-out sbatch --wait leaves its job running), then the daemons.
  if [ -n "${SLURM_CONF:-}" ] && [ -f "$SLURM_CONF" ]; then
    scancel --full --quiet --user="$(id -un)" 2>/dev/null || true
    for _ in $(seq 50); do
      [ -z "$(squeue -h -o %i 2>/dev/null)" ] && break
      sleep 0.2
    done
  fi
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
}
trap cleanup EXIT
fail() {
  echo "slurm_cluster.sh: $*"
  for f in "$work"/log/* "$work"/job-*.out; do [ -f "$f" ] && { echo "== $f"; tail -n 20 "$f"; }; done
  exit 1
}

# munge: a fresh key and a private socket (the system's munged, if any, is not touched).
head -c 1024 /dev/urandom >"$work/munge/munge.key"
chmod 400 "$work/munge/munge.key"
munged --foreground --force --key-file="$work/munge/munge.key" --socket="$work/munge/munge.sock" \
  --pid-file="$work/munge/munged.pid" --log-file="$work/log/munged.log" \
  --seed-file="$work/munge/munged.seed" >"$work/log/munged.out" 2>&1 &
pids+=($!)
for _ in $(seq 50); do
  [ -S "$work/munge/munge.sock" ] && break
  sleep 0.1
done
[ -S "$work/munge/munge.sock" ] || fail "munged did not start"

# Slurm: one node (this host, all its CPUs), ports drawn per run below the ephemeral range so
# that a second run or a system Slurm does not collide.
host=$(hostname -s)
port=$((12000 + RANDOM % 20000))
user=$(id -un)
export SLURM_CONF="$work/slurm.conf"
cat >"$SLURM_CONF" <<EOF
ClusterName=tessera-test
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$port
SlurmdPort=$((port + 1))
SlurmUser=$user
SlurmdUser=$user
AuthType=auth/munge
AuthInfo=socket=$work/munge/munge.sock
CredType=cred/munge
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/log/slurmctld.log
SlurmdLogFile=$work/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/builtin
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
NodeName=$host NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
EOF
slurmctld -D -f "$SLURM_CONF" >"$work/log/slurmctld.out" 2>&1 &
pids+=($!)
slurmd -D -f "$SLURM_CONF" >"$work/log/slurmd.out" 2>&1 &
pids+=($!)
for _ in $(seq 100); do
  sinfo -h -o %T 2>/dev/null | grep -Eq '^idle' && break
  sleep 0.2
done
sinfo -h -o %T 2>/dev/null | grep -Eq '^idle' || fail "the node did not come up idle: $(sinfo 2>&1)"

# Not scripts/env.sh's settings (the script says so): what a user's shell would have.
unset OMPI_MCA_rmaps_base_oversubscribe OMPI_MCA_hwloc_base_binding_policy SLURM_MPI_TYPE
cd "$root"
submit() {  # OUTDIR NAME [VAR=VALUE...]: sbatch --wait of a 2-task job; prints the job id
  local outdir=$1 name=$2
  shift 2
  env "$@" CONFIG=tests/cli/configs/tiny.toml OUT="$outdir/f_%03d.png" TESSERA="$bin" \
    timeout 120 sbatch --wait --parsable --job-name="$name" --nodes=1 --ntasks-per-node=2 \
    --cpus-per-task=1 --time=00:02:00 --output="$work/job-%j.out" \
    scripts/slurm/tessera.sbatch --orbit "${ORBIT:-3}"
}

# 1. A job that works.
set +e
job=$(submit "$work/out" ok)
code=$?
set -e
[ "$code" -eq 0 ] || fail "the job failed (sbatch --wait exit $code)"
job=${job%%;*}
[ -n "$job" ] || fail "sbatch printed no job id"
for f in f_000.png f_001.png f_002.png f.json; do
  [ -s "$work/out/$f" ] || fail "job $job wrote no $f"
done
/usr/bin/python3 -c "
import json, sys
s = json.load(open(sys.argv[1]))
assert len(s['frames']) == 3, len(s['frames'])
assert len(s['ranks']) == 2, len(s['ranks'])
" "$work/out/f.json" || fail "job $job's stats do not hold 3 frames of 2 ranks"
scontrol show job "$job" | grep -q "JobState=COMPLETED" || fail "job $job not COMPLETED"

# 2. Rank 1 throws before frame 1: the job must fail, naming rank 1.
set +e
job=$(ORBIT=30 submit "$work/out_fail" fault TESSERA_FAULT_RANK=1 TESSERA_FAULT_FRAME=1)
code=$?
set -e
job=${job%%;*}
[ -n "$job" ] || fail "sbatch printed no job id for the failing job"
[ "$code" -ne 0 ] || fail "a job whose rank 1 failed exited 0"
[ "$code" -ne 124 ] || fail "a job whose rank 1 failed hung (sbatch --wait timed out)"
scontrol show job "$job" | grep -q "JobState=FAILED" || fail "job $job not FAILED: $(scontrol show job "$job" | grep JobState)"
grep -q "rank 1: injected fault before frame 1" "$work/job-$job.out" || fail "job $job's output does not name rank 1"
echo "slurm_cluster.sh: under slurmctld + slurmd $(slurmd -V | awk '{print $2}'): a 3-frame job completed with its frames and stats; a job whose rank 1 failed ended FAILED naming it"
