#!/usr/bin/env bash
# failure.sh TESSERA CONFIGDIR WORKDIR CASE: a job whose rank fails must end, with a non-zero
# exit code and a message naming the rank, in under 10 seconds.
#   truncated: the raw volume file is one byte short           -> exit 2, names the file
#   rank_throws: rank 1 fails just before frame 2 of an orbit  -> exit 1, names rank 1
#   kill9: one rank is killed with SIGKILL mid-orbit           -> mpirun ends, exit != 0
#   sigterm_one_rank: SIGTERM to rank 0 while it writes an orbit's frames -> the job ends,
#     exit != 0, and no temporary file is left (every frame on disk is under its final name)
#   sigint_convert: SIGINT to `tessera convert` mid-write -> exit 130, neither the output nor its
#     temporary file left
#   write_fails: rank 0's writes start failing mid-orbit (its file size limit lowered to 8 KiB
#     once frames are on disk): the writer thread's error ends the job with exit 1, naming the
#     file; every frame left on disk is complete and no temporary file is left
#   config_on_one_rank: only rank 2's config is missing (a node without the file): an error
#     rank 0 prints for all when every rank has it  -> exit 2, rank 2 prints it itself
#   *_named: the same with TESSERA_NAMED_TEMP_FILES=1, so that outputs are written under temporary
#     names (as on a file system without O_TMPFILE) and the signal handler must remove them
set -u
bin=$1 cfg=$2 work=$3 case=$4
if [[ "$case" == *_named ]]; then
  export TESSERA_NAMED_TEMP_FILES=1  # local ranks inherit mpirun's environment
  case=${case%_named}
fi
source "$(dirname "$0")/../../scripts/env.sh"
mkdir -p "$work"
cd "$work"
start=$(date +%s.%N)
log="$work/$case.log"
# orbit_writing_frames NP [ARGS]: starts a long orbit of tiny.toml at NP ranks that writes its
# frames into frames/ (in the background: $runner) and returns once frames are being written
# (slower builds, e.g. under the sanitizers, take longer to start), at most 30 s.
orbit_writing_frames() {
  local np=$1
  shift
  rm -rf frames && mkdir frames
  timeout 60 mpirun -np "$np" "$bin" render "$cfg/tiny.toml" --orbit 1000000 --set runtime.threads=1 \
    "$@" -o "$work/frames/f_%07d.png" > "$log" 2>&1 &
  runner=$!
  for _ in $(seq 300); do
    [ "$(find "$work/frames" -name 'f_*.png' | wc -l)" -gt 1 ] && break
    sleep 0.1
  done
}
# The ranks of that orbit. Anchored: a rank's command line starts with the binary (mpirun's has
# it further in).
orbit_ranks() { pgrep -f "^$bin render $cfg/tiny.toml --orbit 1000000"; }
case $case in
  truncated)
    head -c 728 /dev/zero > short_9x9x9_uint8.raw
    printf '[volume]\npath = "short_9x9x9_uint8.raw"\n[transfer_function]\npoints = [[0, 0, 0, 0, 0], [255, 1, 1, 1, 1]]\n' > truncated.toml
    timeout 30 mpirun -np 3 "$bin" render truncated.toml -o t.png > "$log" 2>&1
    code=$?
    want_code=2 pattern="rank [0-9]: .*short_9x9x9_uint8.raw: file size is 728 bytes; expected 729"
    ;;
  rank_throws)
    TESSERA_FAULT_RANK=1 TESSERA_FAULT_FRAME=2 timeout 30 mpirun -np 3 -x TESSERA_FAULT_RANK -x TESSERA_FAULT_FRAME \
      "$bin" render "$cfg/tiny.toml" --orbit 50 --set runtime.threads=1 > "$log" 2>&1
    code=$?
    want_code=1 pattern="rank 1: injected fault before frame 2"
    ;;
  kill9)
    timeout 60 mpirun -np 3 "$bin" render "$cfg/tiny.toml" --orbit 100000 --set runtime.threads=1 > "$log" 2>&1 &
    runner=$!
    sleep 3
    victim=$(pgrep -f "$bin render $cfg/tiny.toml --orbit 100000" | tail -n 1)
    [ -n "$victim" ] || { echo "failure.sh: no rank to kill"; cat "$log"; exit 1; }
    start=$(date +%s.%N)
    kill -9 "$victim"
    wait "$runner"
    code=$?
    want_code=nonzero pattern="."
    ;;
  sigterm_one_rank)
    orbit_writing_frames 3
    victim=$(orbit_ranks | head -n 1)
    [ -n "$victim" ] || { echo "failure.sh: no rank to signal"; cat "$log"; exit 1; }
    start=$(date +%s.%N)
    kill -TERM "$victim"
    wait "$runner"
    code=$?
    left=$(find "$work/frames" -name '*tmp*' | wc -l)
    [ "$left" -eq 0 ] || { echo "failure.sh: $left temporary files left"; find "$work/frames" -name '*tmp*' | head; exit 1; }
    [ "$(find "$work/frames" -name 'f_*.png' | wc -l)" -gt 0 ] || { echo "failure.sh: no frame written"; exit 1; }
    want_code=nonzero pattern="terminated \(SIGTERM\)"
    ;;
  sigint_convert)
    printf '[volume]\nprocedural = { dims = [640, 640, 640] }\n[transfer_function]\npoints = [[0, 0, 0, 0, 0], [255, 1, 1, 1, 1]]\n' > big.toml
    rm -f big.tsb big.tsb.tmp.*
    "$bin" convert big.toml big.tsb > "$log" 2>&1 &
    runner=$!
    # A background job of a script starts with SIGINT ignored: signal only once tessera has its
    # handler (SigCgt bit 2 in /proc), and, with named files, once the temporary file exists
    # (a loaded machine takes seconds to get there; at most 30 s).
    for _ in $(seq 300); do
      cgt=$(awk '/^SigCgt:/ {print $2}' "/proc/$runner/status" 2>/dev/null)
      if [ -n "$cgt" ] && (( (16#$cgt >> 1) & 1 )); then
        [ -z "${TESSERA_NAMED_TEMP_FILES:-}" ] && break
        compgen -G "big.tsb.tmp.*" >/dev/null && break
      fi
      sleep 0.1
    done
    sleep 0.5
    start=$(date +%s.%N)
    kill -INT "$runner"
    wait "$runner"
    code=$?
    ls big.tsb* 2>/dev/null && { echo "failure.sh: convert left files"; exit 1; }
    want_code=130 pattern="interrupted \(SIGINT\)"
    ;;
  write_fails)
    orbit_writing_frames 2 --set image.width=320 --set image.height=240
    [ -n "$(orbit_ranks)" ] || { echo "failure.sh: no rank to limit"; cat "$log"; exit 1; }
    # Rank 0 is the one that writes; the ranks' order among the processes is not known here,
    # so both get the limit (rank 1 writes no file).
    start=$(date +%s.%N)
    for p in $(orbit_ranks); do
      prlimit --pid "$p" --fsize=8192 || { echo "failure.sh: prlimit failed"; exit 1; }
    done
    wait "$runner"
    code=$?
    left=$(find "$work/frames" -name '*tmp*' | wc -l)
    [ "$left" -eq 0 ] || { echo "failure.sh: $left temporary files left"; exit 1; }
    for f in "$work"/frames/f_*.png; do
      tail -c 8 "$f" | od -An -c | grep -q "I   E   N   D" || { echo "failure.sh: $f is not a complete PNG"; exit 1; }
    done
    want_code=1 pattern="rank 0: writing .*f_[0-9]{7}\.png.*File too large"
    ;;
  config_on_one_rank)
    # MPMD: ranks 0 and 1 get the config, rank 2 a path that does not exist.
    timeout 30 mpirun -np 2 "$bin" render "$cfg/tiny.toml" --orbit 1000 --set runtime.threads=1 : \
      -np 1 "$bin" render "$work/no_such_config.toml" > "$log" 2>&1
    code=$?
    want_code=2 pattern="rank 2: .*no_such_config.toml: config file not found"
    ;;
  *) echo "failure.sh: unknown case $case"; exit 1 ;;
esac
elapsed=$(python3 -c "import time; print(round(time.time() - $start, 2))")
cat "$log"
echo "failure.sh: $case ended with exit code $code after $elapsed s"
if [ "$code" -eq 124 ]; then echo "failure.sh: the job hung (timeout)"; exit 1; fi
if [ "$want_code" = nonzero ]; then [ "$code" -ne 0 ] || exit 1; else [ "$code" -eq "$want_code" ] || exit 1; fi
grep -Eq -- "$pattern" "$log" || { echo "failure.sh: no message matching: $pattern"; exit 1; }
python3 -c "import sys; sys.exit(0 if $elapsed < 10 else 1)" || { echo "failure.sh: took $elapsed s (limit 10)"; exit 1; }
