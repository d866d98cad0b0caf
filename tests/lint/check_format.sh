#!/usr/bin/env bash
# ctest lint.format: every C++ file of src/, hal/ and tests/ formatted as .clang-format says
# (clang-format --dry-run). Fails with FILE:LINE:COL of each place to re-format, and the
# command that fixes them; fails when clang-format is missing.
#   usage: tests/lint/check_format.sh SOURCE_DIR      (CLANG_FORMAT=PATH picks the binary)
set -euo pipefail
cd "$1"
FORMAT=${CLANG_FORMAT:-clang-format}
fail() { echo "lint.format: FAIL: $*" >&2; exit 1; }
command -v "$FORMAT" >/dev/null ||
  fail "$FORMAT not found (Debian package clang-format; scripts/setup-deps.sh lint installs it)"
[ -f .clang-format ] || fail "$PWD/.clang-format missing"
# The generated table (src/base/shortest_table.inc) and the kernel tier's C files
# (kernel style) are not C++ sources of the project.
mapfile -t files < <(find src hal tests -name '*.cpp' -o -name '*.hpp' | sort)
[ ${#files[@]} -gt 0 ] || fail "no C++ file under $PWD/src, hal, tests"
out=$("$FORMAT" --dry-run --Werror "${files[@]}" 2>&1) && rc=0 || rc=$?
if [ "$rc" -ne 0 ]; then
  # Only the location lines: the code excerpts that follow each would drown them.
  echo "$out" | grep -E '^[^ ].*:[0-9]+:[0-9]+: (warning|error): ' | sort -u -t: -k1,1 -k2,2n
  bad=$(echo "$out" | grep -oE '^[^ :]+:[0-9]+:[0-9]+: ' | cut -d: -f1 | sort -u)
  echo "lint.format: $(echo "$bad" | wc -l) of ${#files[@]} files need re-formatting; from $PWD:"
  echo "  $FORMAT -i $(echo "$bad" | paste -sd' ')"
  exit 1
fi
echo "lint.format: ${#files[@]} files formatted as .clang-format says"
