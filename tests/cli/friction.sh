#!/usr/bin/env bash
# friction.sh TESSERA WRITE_VOLUME CONFIGDIR WORKDIR CASE: what got in a new user's way.
#   convert_spacing: `tessera convert` of a raw file takes --spacing and says which spacing it
#     wrote (without it: the default, and that a raw file has none)
#   hdf5_spacing: an HDF5 dataset without a "spacing" attribute takes volume.spacing from the
#     config (the same frame as the raw copy with that spacing); one with the attribute accepts
#     an equal volume.spacing and refuses a different one, naming both
#   set_replaces_source: --set volume.path on a config with volume.procedural renders the file
set -eu
bin=$1 write=$2 cfg=$3 work=$4 case=$5
mkdir -p "$work/$case"
cd "$work/$case"
raw=t_40x40x48_uint8.raw
"$bin" convert "$cfg/tiny.toml" "$raw" > /dev/null 2>&1
tf=$(sed -n '/^\[transfer_function\]/,/^points/p' "$cfg/tiny.toml")
case $case in
  convert_spacing)
    "$bin" convert "$raw" half.tsb --spacing 0.5,0.5,0.25 2> log.txt
    grep -q "spacing 0.5 x 0.5 x 0.25, as" log.txt || { cat log.txt; exit 1; }
    "$bin" convert "$raw" one.tsb 2> log1.txt
    grep -q "spacing 1 x 1 x 1 (a raw file has none: the default; pass --spacing X,Y,Z)" log1.txt \
      || { cat log1.txt; exit 1; }
    # The spacing is in the file: rendered, the bricked copy matches the raw one with it.
    printf '[volume]\npath = "%s"\nspacing = [0.5, 0.5, 0.25]\n%s\n[image]\nwidth = 48\nheight = 40\n' "$raw" "$tf" > raw.toml
    printf '[volume]\npath = "half.tsb"\n%s\n[image]\nwidth = 48\nheight = 40\n' "$tf" > tsb.toml
    "$bin" render raw.toml -o raw.png 2> /dev/null
    "$bin" render tsb.toml -o tsb.png 2> /dev/null
    cmp raw.png tsb.png
    ;;
  hdf5_spacing)
    "$write" "$raw" 40 40 48 uint8 bare.h5 --no-spacing
    "$write" "$raw" 40 40 48 uint8 half.h5 --spacing=0.5,0.5,0.5
    printf '[volume]\npath = "%s"\nspacing = [0.5, 0.5, 0.5]\n%s\n[image]\nwidth = 48\nheight = 40\n' "$raw" "$tf" > raw.toml
    for f in bare half; do
      printf '[volume]\npath = "%s.h5"\ndataset = "/volume"\nspacing = [0.5, 0.5, 0.5]\n%s\n[image]\nwidth = 48\nheight = 40\n' "$f" "$tf" > $f.toml
    done
    "$bin" render raw.toml -o raw.png 2> /dev/null
    "$bin" render bare.toml -o bare.png 2> /dev/null
    "$bin" render half.toml -o half.png 2> /dev/null
    cmp raw.png bare.png
    cmp raw.png half.png
    set +e
    out=$("$bin" render half.toml --set "volume.spacing=[0.25,0.5,0.5]" 2>&1)
    code=$?
    set -e
    [ "$code" -eq 2 ] || { echo "$out"; echo "friction.sh: exit $code, expected 2"; exit 1; }
    grep -q "volume.spacing = \[0.25, 0.5, 0.5\] differs from the spacing 0.5 x 0.5 x 0.5 in half.h5" <<<"$out" \
      || { echo "$out"; exit 1; }
    ;;
  set_replaces_source)
    "$bin" render "$cfg/tiny.toml" -o procedural.png 2> /dev/null
    "$bin" render "$cfg/tiny.toml" --set "volume.path=\"$work/$case/$raw\"" -o file.png 2> /dev/null
    cmp procedural.png file.png
    # And back: a file config pointed at the procedural volume.
    printf '[volume]\npath = "%s"\n%s\n' "$raw" "$tf" > file.toml
    "$bin" render file.toml --set "volume.procedural={dims=[40,40,48]}" -o back.png 2> /dev/null
    "$bin" render file.toml -o file2.png 2> /dev/null
    cmp back.png file2.png
    ;;
  *) echo "friction.sh: unknown case $case"; exit 1 ;;
esac
echo "friction.sh: $case passed"
