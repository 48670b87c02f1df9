#!/usr/bin/env bash
# The whole test suite: installs what is missing, checks the C++ formatting (clang-format, with
# .clang-format), fetches the brain data set, builds (Release, -Werror), runs every test through
# ctest (unit, end-to-end and mpirun tests), then builds the runtime under ThreadSanitizer and
# runs its tests there.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
"$root/scripts/install_deps.sh"
"$root/scripts/check_format.sh"
"$root/scripts/fetch_brain.sh"
source "$root/scripts/env.sh"
"$root/scripts/build.sh" -DTESSERA_WERROR=ON
ctest --test-dir "$root/build" -j "$(nproc)" --output-on-failure
cmake -S "$root" -B "$root/build-tsan" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DTESSERA_ONLY_RUNTIME=ON -DTESSERA_SANITIZE=thread -DTESSERA_WERROR=ON >/dev/null
cmake --build "$root/build-tsan" -j "$(nproc)"
TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1" \
  ctest --test-dir "$root/build-tsan" -j "$(nproc)" --output-on-failure
