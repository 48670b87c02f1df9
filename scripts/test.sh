#!/usr/bin/env bash
# The whole test suite: installs what is missing, checks the C++ formatting (clang-format, with
# .clang-format), fetches the brain data set, builds (Release, -Werror), runs every test through
# ctest (unit, end-to-end, mpirun and single-node Slurm tests) and a short stress run, then builds
# the runtime under ThreadSanitizer and runs its tests there, and the frame renderer's threaded
# tests (chains, block cache, prefetch), then builds everything under AddressSanitizer +
# UndefinedBehaviorSanitizer and runs the unit, end-to-end and mpirun tests again there, and last
# builds the fuzz targets with clang and runs each for 30 s after replaying every input that ever
# crashed one (docs/testing.md).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
"$root/scripts/install_deps.sh"
"$root/scripts/check_format.sh"
"$root/scripts/fetch_brain.sh"
source "$root/scripts/env.sh"
"$root/scripts/build.sh" -DTESSERA_WERROR=ON
ctest --test-dir "$root/build" -j "$(nproc)" --output-on-failure
# Stress, short: 20 random orbits at np 2-7 with injected faults (scripts/stress; 500 runs are
# quoted in docs/testing.md).
"$root/scripts/stress" --runs 20 --seed 7 --build "$root/build"
cmake -S "$root" -B "$root/build-tsan" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DTESSERA_ONLY_RUNTIME=ON -DTESSERA_SANITIZE=thread -DTESSERA_WERROR=ON >/dev/null
cmake --build "$root/build-tsan" -j "$(nproc)"
TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1" \
  ctest --test-dir "$root/build-tsan" -j "$(nproc)" --output-on-failure
# The task scheme's chains, the block cache and the prefetches under ThreadSanitizer: every
# offline test, the tile stealing, output frame and block cache tests, the run-to-run, culling,
# orbit and split-tile frame tests (Embree is not instrumented: tests/tsan_embree.supp).
cmake -S "$root" -B "$root/build-tsan-composite" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DTESSERA_SANITIZE=thread >/dev/null
cmake --build "$root/build-tsan-composite" -j "$(nproc)" --target test_composite
TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1 suppressions=$root/tests/tsan_embree.supp" \
  "$root/build-tsan-composite/tests/composite/test_composite" \
  "[offline],[tile_stealing],[output_frame],[block_cache],frames are bit-identical run to run,an orbit of frames renders each frame with its own camera,opacity culling skips hidden blocks and keeps frames within one level,frames with heavy tiles split equal the single-rank frames"
# Memory errors and undefined behaviour: the whole suite again, built with
# -fsanitize=address,undefined (-O1; undefined behaviour aborts the test that hits it; about 17
# minutes on 2 cores), except the packaging test (its outside project is not built with the
# sanitizers) and the two tests of 2 GiB messages (label "large": 8 GiB of memory). Leaks: Open
# MPI allocates once and never frees, and its frames cannot be named with the fast unwinder, so
# processes under MPI run without leak detection; the unit tests of the runtime, render and CLI
# modules (which do not start MPI) run again with it.
cmake -S "$root" -B "$root/build-asan" -G Ninja -DCMAKE_BUILD_TYPE=Debug -DCMAKE_CXX_FLAGS_DEBUG=-O1 \
  -DTESSERA_SANITIZE=address,undefined >/dev/null
cmake --build "$root/build-asan" -j "$(nproc)"
ASAN_OPTIONS="allocator_may_return_null=1:detect_leaks=0" UBSAN_OPTIONS="print_stacktrace=1" \
  ctest --test-dir "$root/build-asan" -j "$(nproc)" -LE large -E '^package\.' --output-on-failure
for t in runtime/test_runtime render/test_render cli/test_cli; do
  ASAN_OPTIONS="allocator_may_return_null=1:detect_leaks=1" UBSAN_OPTIONS="print_stacktrace=1" \
    "$root/build-asan/tests/$t"
done
# Fuzzing (libFuzzer, clang, ASan + UBSan): the regressions, then 30 s of each target, two at a
# time, from a fixed seed (about 6 minutes with the build). scripts/fuzz --seconds N runs them
# for longer.
"$root/scripts/fuzz" --seconds 30 --seed 1 --jobs "$(nproc)"
