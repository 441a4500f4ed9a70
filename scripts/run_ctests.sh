#!/usr/bin/env bash
# Run cmocka test binaries; print one line per binary and a closing summary; fail on any failure.
set -u
variant=$1; shift
pass=0; fail=0; failed=()
for t in "$@"; do
  if out=$("$t" 2>&1); then
    pass=$((pass + 1))
    echo "  ok   [$variant] $(basename "$t") — $(grep -E 'PASSED' <<<"$out" | tail -1 | sed 's/^\[ *PASSED *\] *//')"
  else
    fail=$((fail + 1)); failed+=("$t")
    echo "  FAIL [$variant] $(basename "$t")"
    sed 's/^/       /' <<<"$out"
  fi
done
echo "ctest [$variant]: $pass passed, $fail failed"
((fail == 0))
