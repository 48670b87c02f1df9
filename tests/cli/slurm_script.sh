#!/usr/bin/env bash
# slurm_script.sh ROOT WORK: scripts/slurm/tessera.sbatch's own logic, with a stand-in srun on
# PATH (slurm_cluster.sh runs the script under a real Slurm): it picks pmix where srun offers it,
# else pmi2, keeps a SLURM_MPI_TYPE the user set, and names the default stats file after OUT
# without its frame-number field.
set -euo pipefail
root=$1 work=$2/slurm_script
rm -rf "$work" && mkdir -p "$work/bin"
cat >"$work/bin/srun" <<'SH'
#!/usr/bin/env bash
if [ "$1" = "--mpi=list" ]; then printf 'MPI plugin types are...\n\tnone\n%s\n' "$PLUGINS"; exit 0; fi
printf 'SLURM_MPI_TYPE=%s\n' "${SLURM_MPI_TYPE:-}" >"$RECORD"
printf '%s\n' "$@" >>"$RECORD"
SH
chmod +x "$work/bin/srun"
run() {  # PLUGINS [VAR=VALUE]: runs the script, leaves srun's record in $work/record
  local plugins=$1
  shift
  env -u SLURM_MPI_TYPE "$@" PATH="$work/bin:$PATH" PLUGINS="$plugins" RECORD="$work/record" SLURM_SUBMIT_DIR="$root" \
    OUT="$work/out/brain_%04d.png" bash "$root/scripts/slurm/tessera.sbatch" --orbit 3 >/dev/null
}
fail() { echo "slurm_script.sh: $*"; cat "$work/record"; exit 1; }
run "$(printf '\tpmi2\n\tpmix\nspecific pmix plugin versions available: pmix_v4')"
grep -qx "SLURM_MPI_TYPE=pmix" "$work/record" || fail "pmix not picked"
grep -qx -- "$work/out/brain.json" "$work/record" || fail "stats not named brain.json"
grep -qx -- "$work/out/brain_%04d.png" "$work/record" || fail "OUT not passed on"
run "$(printf '\tpmi2')"
grep -qx "SLURM_MPI_TYPE=pmi2" "$work/record" || fail "pmi2 not picked"
run "$(printf '\tpmix')" SLURM_MPI_TYPE=none
grep -qx "SLURM_MPI_TYPE=none" "$work/record" || fail "the user's SLURM_MPI_TYPE not kept"
echo "slurm_script.sh: pmix, then pmi2, the user's choice kept; stats named brain.json"
