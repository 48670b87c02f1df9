#!/usr/bin/env bash
# outside_project.sh BUILD SOURCE WORK: installs the build (cmake --install) into WORK/prefix,
# builds the in-situ example cli/gray_scott as an outside project against it
# (find_package(Tessera) + Tessera::tessera, its dependencies found by the package config), and
# runs it with mpirun -np 2: it must write its frames.
set -euo pipefail
build=$1 src=$2 work=$3
source "$src/scripts/env.sh"
prefix="$work/prefix"
rm -rf "$prefix" "$work/app-build" "$work/app-out"
cmake --install "$build" --prefix "$prefix" >/dev/null
cmake -S "$src/cli/gray_scott" -B "$work/app-build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$prefix" >"$work/app-configure.log" || { cat "$work/app-configure.log"; exit 1; }
cmake --build "$work/app-build" >"$work/app-build.log" || { cat "$work/app-build.log"; exit 1; }
# The outside build used the installed package, not the source tree.
grep -q "Tessera_DIR:PATH=$prefix" "$work/app-build/CMakeCache.txt"
mkdir -p "$work/app-out"
mpirun -np 2 "$work/app-build/gray_scott" --n 32 --steps 100 --every 50 --size 64x48 --out "$work/app-out"
test -s "$work/app-out/frame_0001.png" && test -s "$work/app-out/frame_0002.png"
echo "outside_project.sh: built against $prefix and rendered 2 frames at np 2"
