#!/usr/bin/env bash
# non_utf8.sh TESSERA CONFIGDIR WORKDIR: a config and a volume whose paths are not UTF-8 render;
# the stats name the path with U+FFFD for the bad byte (paths are bytes; JSON is UTF-8).
set -eu
bin=$1 cfg=$2 work=$3
dir="$work/nonutf8_"$'\xff'
rm -rf "$dir" && mkdir -p "$dir"
"$bin" convert "$cfg/tiny.toml" "$dir/v_40x40x48_uint8.raw" 2> /dev/null
sed '/^procedural/d; s/^\[volume\]/[volume]\npath = "v_40x40x48_uint8.raw"/' "$cfg/tiny.toml" > "$dir/c.toml"
"$bin" render "$dir/c.toml" -o "$work/nonutf8.png" --stats "$work/nonutf8.json"
test -s "$work/nonutf8.png"
grep -q "nonutf8_"$'\xef\xbf\xbd' "$work/nonutf8.json" || { echo "non_utf8.sh: no U+FFFD in the stats"; exit 1; }
echo "non_utf8.sh: passed"
