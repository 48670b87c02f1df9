#!/usr/bin/env bash
# nrrd_paths.sh TESSERA WRITE_VOLUME WORKDIR: a detached NRRD header's `data file` follows the
# NRRD specification (docs/formats.md): a path relative to the header's directory, `..` included,
# or an absolute path; `byte skip: -1` reads the data file's last voxels-worth of bytes. Each
# renders the same frame as the raw original.
set -eu
bin=$1 write=$2 work=$3
rm -rf "$work/nrrd_paths" && mkdir -p "$work/nrrd_paths/headers" "$work/nrrd_paths/data"
cd "$work/nrrd_paths"
/usr/bin/python3 -c "
import struct
open('data/v_12x10x8_uint16.raw', 'wb').write(b''.join(struct.pack('<H', (i * 37) % 65536) for i in range(960)))"
"$write" data/v_12x10x8_uint16.raw 12 10 8 uint16 data/v.nhdr
head=$(sed '/^data file:/d' data/v.nhdr | sed '/^$/d')
# Leading junk, then the voxels: byte skip -1 must find them at the end.
{ head -c 333 /dev/urandom; cat data/v.raw; } > data/tail.raw
printf '%s\ndata file: ../data/v.raw\n\n' "$head" > headers/up.nhdr
printf '%s\ndata file: %s\n\n' "$head" "$PWD/data/v.raw" > headers/absolute.nhdr
printf '%s\nbyte skip: -1\ndata file: ../data/tail.raw\n\n' "$head" > headers/tail.nhdr
tf='[transfer_function]
points = [[0, 0, 0, 0, 0], [65535, 1, 1, 1, 1]]
[image]
width = 48
height = 40'
render() {  # render NAME PATH: renders PATH to NAME.png
  printf '[volume]\npath = "%s"\n%s\n' "$2" "$tf" > "$1.toml"
  "$bin" render "$1.toml" -o "$1.png" 2> "$1.log" || { cat "$1.log"; exit 1; }
}
render raw "$PWD/data/v_12x10x8_uint16.raw"
for h in up absolute tail; do
  render "$h" "$PWD/headers/$h.nhdr"
  cmp raw.png "$h.png" || { echo "nrrd_paths.sh: $h differs from the raw original"; exit 1; }
done
echo "nrrd_paths.sh: passed"
