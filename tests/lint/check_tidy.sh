#!/usr/bin/env bash
# ctest lint.tidy: clang-tidy (the checks of .clang-tidy) over the project's own .cpp
# files in src/ and hal/ (their headers through HeaderFilterRegex), with the compile
# commands of BUILD_DIR (CMAKE_EXPORT_COMPILE_COMMANDS). Fails with each finding as
# FILE:LINE:COL: warning: ... [check]; fails when clang-tidy is missing.
#   usage: tests/lint/check_tidy.sh SOURCE_DIR BUILD_DIR
#   LINT_JOBS=N runs N clang-tidy processes at once (default 2); CLANG_TIDY=PATH picks the binary.
set -euo pipefail
SRC=$(cd "$1" && pwd)
BUILD=$(cd "$2" && pwd)
TIDY=${CLANG_TIDY:-clang-tidy}
fail() { echo "lint.tidy: FAIL: $*" >&2; exit 1; }
command -v "$TIDY" >/dev/null ||
  fail "$TIDY not found (Debian package clang-tidy; scripts/setup-deps.sh lint installs it)"
[ -f "$BUILD/compile_commands.json" ] ||
  fail "$BUILD/compile_commands.json missing (configure with -DCMAKE_EXPORT_COMPILE_COMMANDS=ON)"
# The translation units of src/ and hal/ that this build compiles, each once.
mapfile -t files < <(python3 - "$BUILD/compile_commands.json" "$SRC" <<'PY'
import json, os, sys
src = sys.argv[2]
seen = set()
for e in json.load(open(sys.argv[1])):
    f = os.path.normpath(os.path.join(e["directory"], e["file"]))
    rel = os.path.relpath(f, src)
    if rel.split(os.sep)[0] in ("src", "hal") and f.endswith(".cpp") and f not in seen:
        seen.add(f)
        print(f)
PY
)
[ ${#files[@]} -gt 0 ] || fail "no src/ or hal/ file in $BUILD/compile_commands.json"
T=$(mktemp -d)
trap 'rm -rf "$T"' EXIT
# One log per file, so that parallel runs do not interleave. The GCC build's flags that
# clang does not know (-Wno-restrict, --param) are not findings.
printf '%s\n' "${files[@]}" | xargs -P "${LINT_JOBS:-2}" -I{} sh -c \
  '"$0" -p "$1" --quiet --extra-arg=-Wno-unknown-warning-option "$2" > "$3/$(echo "$2" | tr / _).log" 2>&1 || true' \
  "$TIDY" "$BUILD" {} "$T"
# A header's findings come once per file that includes it: print each once.
cat "$T"/*.log | grep -E '^/.*: (warning|error): ' | sed "s#^$SRC/##" | sort -u > "$T/findings" || true
n=$(wc -l < "$T/findings")
if [ "$n" -gt 0 ]; then
  cat "$T/findings"
  echo "lint.tidy: $n finding(s) in ${#files[@]} files; by check:"
  grep -o '\[[^]]*\]$' "$T/findings" | sort | uniq -c | sort -rn
  exit 1
fi
echo "lint.tidy: ${#files[@]} files, no findings"
