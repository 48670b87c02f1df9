#!/usr/bin/env bash
#SBATCH --job-name=tessera
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=2
#SBATCH --cpus-per-task=8
#SBATCH --time=00:30:00
#SBATCH --output=tessera-%j.out
#
# Tessera on a Slurm cluster: one MPI rank per Slurm task, THREADS worker threads per rank
# (runtime.threads), each rank bound to its own cores. Adjust the #SBATCH lines to your nodes:
# ntasks-per-node x cpus-per-task should be the cores of a node (e.g. one rank per socket).
# See docs/running.md.
#
# Submit from the repository root; arguments after the script go to `tessera render`:
#   CONFIG=configs/brain.toml OUT=out/brain_%04d.png sbatch scripts/slurm/tessera.sbatch --orbit 36
#
# Parameters (environment variables; sbatch passes the submitting shell's environment on):
#   CONFIG   the TOML config                        (default configs/default.toml)
#   THREADS  worker threads per rank                (default $SLURM_CPUS_PER_TASK)
#   OUT      output image, .png or .exr; %d in the name writes every frame of an orbit
#                                                   (default out/tessera-$SLURM_JOB_ID.png)
#   STATS    statistics JSON                        (default OUT with .json, its printf
#                                                   field dropped: out/brain_%04d.png -> out/brain.json)
#   TESSERA  the tessera binary                     (default build/cli/tessera)
#
# Files: every rank opens the volume file and checks the output directories, and rank 0 writes
# the image and the statistics, so CONFIG, the volume it names, OUT and STATS must be on a file
# system that every node sees under the same path. Do not source scripts/env.sh here: its
# settings are for one host (oversubscription, no binding) and would undo the binding below.
# Across nodes Tessera needs MPI_THREAD_MULTIPLE, two-sided point-to-point messages and, by
# default, one-sided MPI (RMA): finished tiles are put into a window on rank 0
# (composite.tile_transfer = "one-sided"). Open MPI 4.1's RMA fails across nodes over TCP under
# MPI_THREAD_MULTIPLE, so on a TCP cluster send the tiles two-sided instead:
#   CONFIG=configs/brain.toml sbatch scripts/slurm/tessera.sbatch --set composite.tile_transfer=\"two-sided\"
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-.}"

CONFIG=${CONFIG:-configs/default.toml}
THREADS=${THREADS:-${SLURM_CPUS_PER_TASK:-1}}
OUT=${OUT:-out/tessera-${SLURM_JOB_ID:-0}.png}
# The default stats name is OUT's without its frame-number field (one file for the whole run).
stem=$(printf '%s' "${OUT%.*}" | sed -E 's/[_.-]?%0?[0-9]{0,2}d//')
STATS=${STATS:-$stem.json}
TESSERA=${TESSERA:-build/cli/tessera}
mkdir -p "$(dirname "$OUT")" "$(dirname "$STATS")"

# Tessera does not use OpenMP: its threads are the runtime's workers (THREADS), one MPI progress
# thread and the waiting main thread per rank. OMP_NUM_THREADS=1 keeps any OpenMP code in the
# libraries it links from starting threads of its own on the rank's cores.
export OMP_NUM_THREADS=1

# srun starts the ranks through a PMI plugin that Open MPI must support: Debian's Open MPI has
# no support for Slurm's own PMI ("OMPI was not built with SLURM's PMI support") but works with
# PMIx. Unless SLURM_MPI_TYPE says otherwise, take pmix where
# srun offers it, else pmi2, else srun's default.
if [ -z "${SLURM_MPI_TYPE:-}" ]; then
  plugins=$(srun --mpi=list 2>&1 || true)
  if grep -Eqw 'pmix(_v[0-9]+)?' <<<"$plugins"; then
    export SLURM_MPI_TYPE=pmix
  elif grep -qw pmi2 <<<"$plugins"; then
    export SLURM_MPI_TYPE=pmi2
  fi
fi

# With --cpu-bind=cores each rank's affinity mask holds its --cpus-per-task cores, which is also
# what runtime.threads=0 would pick. Slurm 22.05 stopped handing the job's --cpus-per-task on
# to srun; the explicit flag works with every version.
srun --cpu-bind=cores --cpus-per-task="${SLURM_CPUS_PER_TASK:-1}" \
  "$TESSERA" render "$CONFIG" -o "$OUT" --stats "$STATS" --set runtime.threads="$THREADS" "$@"

# The alternative with Open MPI's own launcher inside the allocation. It takes the hosts from
# Slurm; ppr:N:node places N ranks per node and pe=THREADS binds each rank to THREADS cores:
# mpirun -np "$SLURM_NTASKS" --map-by "ppr:${SLURM_NTASKS_PER_NODE}:node:pe=$THREADS" \
#   "$TESSERA" render "$CONFIG" -o "$OUT" --stats "$STATS" --set runtime.threads="$THREADS" "$@"
