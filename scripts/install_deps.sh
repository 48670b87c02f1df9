#!/usr/bin/env bash
# Installs Tessera's build and test dependencies from Debian 12's archive if any is missing.
# Safe to run repeatedly; uses sudo when not root.
set -euo pipefail
packages=(cmake ninja-build g++ pkg-config python3 clang-format clang libclang-rt-14-dev
  slurmctld slurmd slurm-client munge
  libopenmpi-dev openmpi-bin libembree-dev libopenimageio-dev openimageio-tools libopencv-core-dev
  libcli11-dev libspdlog-dev catch2 libtomlplusplus-dev nlohmann-json3-dev
  libnifti2-dev libhdf5-dev zlib1g-dev)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "install_deps: installing ${missing[*]}"
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo=sudo
  $sudo apt-get update -q
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends "${missing[@]}"
fi
