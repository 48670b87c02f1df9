#!/usr/bin/env bash
# bad_files.sh TESSERA WRITE_VOLUME WORK CASE PATTERN: makes the damaged file of CASE (a copy of a
# small volume, then truncated, edited or replaced), renders a config that names it, and passes
# if tessera exits with 2 and its output matches the extended regular expression PATTERN.
set -uo pipefail
bin=$1 writer=$2 work=$3 case=$4 pattern=$5
dir="$work/bad_files/$case"
rm -rf "$dir" && mkdir -p "$dir"
# A 12x10x8 uint16 raw volume with distinct values.
/usr/bin/python3 -c "
import struct, sys
open(sys.argv[1], 'wb').write(b''.join(struct.pack('<H', (i * 37) % 65536) for i in range(12 * 10 * 8)))
" "$dir/v_12x10x8_uint16.raw"
raw="$dir/v_12x10x8_uint16.raw"
copy() { "$writer" "$raw" 12 10 8 uint16 "$dir/$1" >/dev/null || exit 1; }
cut_end() { truncate -s "-$2" "$dir/$1"; }
edit() { /usr/bin/python3 -c "
import sys
p, old, new = sys.argv[1], sys.argv[2].encode(), sys.argv[3].encode()
b = open(p, 'rb').read()
assert old in b, (p, old)
open(p, 'wb').write(b.replace(old, new, 1))" "$dir/$1" "$2" "$3"; }
poke() { /usr/bin/python3 -c "
import struct, sys
p, at, fmt, v = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
b = bytearray(open(p, 'rb').read())
struct.pack_into(fmt, b, at, int(v))
open(p, 'wb').write(b)" "$dir/$1" "$2" "$3" "$4"; }
# An input fuzzing crashed on (tests/fuzz/regressions), as the file the config names.
regression() { cp "$(dirname "$0")/../fuzz/regressions/$1" "$dir/$2"; }
dataset=""
case "$case" in
  raw_directory) mkdir "$dir/d_12x10x8_uint16.raw"; file=d_12x10x8_uint16.raw ;;
  nrrd_truncated) copy v.nrrd; cut_end v.nrrd 10; file=v.nrrd ;;
  nrrd_dims_mismatch) copy v.nrrd; edit v.nrrd "sizes: 12 10 8" "sizes: 12 10 9"; file=v.nrrd ;;
  nrrd_unsupported_type) copy v.nrrd; edit v.nrrd "type: uint16" "type: int64"; file=v.nrrd ;;
  nrrd_unsupported_encoding) copy v.nrrd; edit v.nrrd "encoding: raw" "encoding: bzip2"; file=v.nrrd ;;
  nrrd_gzip_truncated) copy v.gz.nrrd; cut_end v.gz.nrrd 20; file=v.gz.nrrd ;;
  nrrd_detached_missing_data) copy v.nhdr; rm -f "$dir"/v.raw "$dir"/*.raw.*; rm -f "$dir/v.raw"; file=v.nhdr ;;
  nrrd_directory) mkdir "$dir/d.nrrd"; file=d.nrrd ;;
  nifti_truncated) copy v.nii; cut_end v.nii 10; file=v.nii ;;
  nifti_dims_mismatch) copy v.nii; poke v.nii 46 '<h' 9; file=v.nii ;;
  nifti_unsupported_type) copy v.nii; poke v.nii 70 '<h' 128; poke v.nii 72 '<h' 24; file=v.nii ;;
  nifti_gz_truncated) copy v.nii.gz; cut_end v.nii.gz 30; file=v.nii.gz ;;
  nifti_directory) mkdir "$dir/d.nii"; file=d.nii ;;
  hdf5_truncated) copy v.h5; cut_end v.h5 1000; file=v.h5; dataset=/volume ;;
  hdf5_missing_dataset) copy v.h5; file=v.h5; dataset=/density ;;
  hdf5_not_3d) copy v.h5; file=v.h5; dataset=/plane ;;
  hdf5_unsupported_type) copy v.h5; file=v.h5; dataset=/int64 ;;
  hdf5_group) copy v.h5; file=v.h5; dataset=/ ;;
  hdf5_directory) mkdir "$dir/d.h5"; file=d.h5; dataset=/volume ;;
  bricked_truncated) "$bin" convert "$raw" "$dir/v.tsb" --block-size 4 >/dev/null; cut_end v.tsb 100; file=v.tsb ;;
  bricked_foreign) copy v.nrrd; mv "$dir/v.nrrd" "$dir/v.tsb"; file=v.tsb ;;
  bricked_directory) mkdir "$dir/d.tsb"; file=d.tsb ;;
  raw_fifo) mkfifo "$dir/f_12x10x8_uint16.raw"; file=f_12x10x8_uint16.raw ;;
  nrrd_fifo) mkfifo "$dir/f.nrrd"; file=f.nrrd ;;
  nrrd_detached_fifo) copy v.nhdr; rm -f "$dir/v.raw"; mkfifo "$dir/v.raw"; file=v.nhdr ;;
  nifti_fifo) mkfifo "$dir/f.nii"; file=f.nii ;;
  hdf5_fifo) mkfifo "$dir/f.h5"; file=f.h5; dataset=/volume ;;
  bricked_fifo) mkfifo "$dir/f.tsb"; file=f.tsb ;;
  fuzz_nifti2_dim0_past_7) regression nifti/nifti2_dim0_past_7_overruns_nifticlib_stack.nii r.nii; file=r.nii ;;
  fuzz_nifti2_dim0_768) regression nifti/nifti2_dim0_768_overruns_nifticlib_stack.nii r.nii; file=r.nii ;;
  fuzz_nifti_vox_offset_overflow) regression nifti/vox_offset_plus_voxels_overflows.nii r.nii; file=r.nii ;;
  fuzz_nifti_extension_claim) regression nifti/extension_claims_541_mb_nifticlib_allocates.nii r.nii; file=r.nii ;;
  fuzz_bricked_block_count) regression bricked/header_claims_2e24_blocks_before_table_check.tsb r.tsb; file=r.tsb ;;
  *) echo "bad_files.sh: unknown case $case"; exit 1 ;;
esac
for mode in in-situ offline; do
  {
    echo "[volume]"
    echo "path = \"$dir/$file\""
    echo "mode = \"$mode\""
    [ -n "$dataset" ] && echo "dataset = \"$dataset\""
    echo "[transfer_function]"
    echo "points = [[0, 0, 0, 1, 0], [65535, 1, 1, 1, 0.5]]"
    echo "[image]"
    echo "width = 32"
    echo "height = 24"
  } >"$dir/c.toml"
  output=$("$bin" render "$dir/c.toml" 2>&1)
  status=$?
  echo "$output"
  [ "$status" -eq 2 ] || { echo "bad_files.sh: $case ($mode): exit code $status; expected 2"; exit 1; }
  grep -Eq -- "$pattern" <<<"$output" || { echo "bad_files.sh: $case ($mode): output does not match: $pattern"; exit 1; }
done
echo "bad_files.sh: $case: exit 2 with the expected message, in-situ and offline"
