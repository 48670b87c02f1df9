#!/usr/bin/env bash
# Fetches the Colin27 MRI brain (ch2better, 301x370x316 uint8, 0.5 mm) from Debian's package
# mricron-data and converts its NIfTI-1 file to data/ch2better_301x370x316_uint8.raw.
# Idempotent; needs apt-get (no root needed for `apt-get download`) and python3.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out="$root/data/ch2better_301x370x316_uint8.raw"
[ -s "$out" ] && { echo "fetch_brain: $out already present"; exit 0; }
mkdir -p "$root/data"
src=/usr/share/mricron/templates/ch2better.nii.gz
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
if [ ! -f "$src" ]; then
  if ! (cd "$work" && apt-get download mricron-data >/dev/null 2>&1); then
    # A machine with no package lists yet: fetch them once, then retry.
    sudo=""
    [ "$(id -u)" -eq 0 ] || sudo=sudo
    $sudo apt-get update -q >/dev/null
    (cd "$work" && apt-get download mricron-data >/dev/null)
  fi
  dpkg-deb -x "$work"/mricron-data_*.deb "$work/pkg"
  src="$work/pkg/usr/share/mricron/templates/ch2better.nii.gz"
fi
python3 - "$src" "$out.tmp.$$" <<'PY'
import gzip, struct, sys
data = gzip.open(sys.argv[1], "rb").read()
if struct.unpack_from("<i", data, 0)[0] != 348:
    sys.exit(f"{sys.argv[1]}: not a little-endian NIfTI-1 file")
dims = struct.unpack_from("<8h", data, 40)
datatype = struct.unpack_from("<h", data, 70)[0]
offset = int(struct.unpack_from("<f", data, 108)[0])
if dims[1:4] != (301, 370, 316) or datatype != 2:
    sys.exit(f"{sys.argv[1]}: dims {dims[1:4]} datatype {datatype}; expected 301x370x316 uint8 (2)")
voxels = data[offset:offset + 301 * 370 * 316]
if len(voxels) != 301 * 370 * 316:
    sys.exit(f"{sys.argv[1]}: truncated voxel data")
open(sys.argv[2], "wb").write(voxels)
PY
mv "$out.tmp.$$" "$out"
echo "fetch_brain: wrote $out"
