#!/usr/bin/env bash
# expect.sh CODE PATTERN COMMAND...: runs COMMAND, passes if it exits with CODE and its combined
# output matches the extended regular expression PATTERN.
set -u
code=$1 pattern=$2
shift 2
output=$("$@" 2>&1)
status=$?
echo "$output"
if [ "$status" -ne "$code" ]; then
  echo "expect.sh: exit code $status; expected $code" >&2
  exit 1
fi
if ! grep -Eq -- "$pattern" <<<"$output"; then
  echo "expect.sh: output does not match: $pattern" >&2
  exit 1
fi
