#!/usr/bin/env bash
# ctest lint.tree: the shape rules of the tree that a reader relies on (docs/architecture.md).
#   - hal/ includes nothing of io/ or estimation/ (hal knows only Sample and its own config);
#   - src/ uses no Eigen::internal;
#   - the filter stays readable: ukf.cpp + ukf.hpp at most 800 lines, the kernels at most 250;
#   - README.md at most 350 lines;
#   - no tracked file refers to a path outside the repository, or speaks of how the
#     software was made (work periods, issue numbers) instead of what it is.
# Fails naming each file and line that breaks a rule.
#   usage: tests/lint/check_tree.sh SOURCE_DIR
set -uo pipefail
cd "$1" || exit 1
bad=0
fail() { echo "lint.tree: FAIL: $*"; bad=1; }
hits() { [ -n "$1" ] && { fail "$2"; echo "$1" | head -20; }; }
if git rev-parse --is-inside-work-tree >/dev/null 2>&1; then
  mapfile -t files < <(git ls-files)
else
  mapfile -t files < <(find . -path ./build\* -prune -o -type f -print | sed 's#^\./##')
fi
self=tests/lint/check_tree.sh
others=()
for f in "${files[@]}"; do [ "$f" != "$self" ] && [ -f "$f" ] && others+=("$f"); done

hits "$(grep -rnE '#include "(io|estimation)/' hal/)" "hal/ includes io/ or estimation/ headers"
hits "$(grep -rn 'Eigen::internal' src/)" "src/ uses Eigen::internal"
ukf=$(cat src/estimation/ukf.cpp src/estimation/ukf.hpp | wc -l)
[ "$ukf" -le 800 ] || fail "src/estimation/ukf.cpp + ukf.hpp: $ukf lines, at most 800"
kern=$(wc -l < src/estimation/ukf_kernels.hpp)
[ "$kern" -le 250 ] || fail "src/estimation/ukf_kernels.hpp: $kern lines, at most 250"
readme=$(wc -l < README.md)
[ "$readme" -le 350 ] || fail "README.md: $readme lines, at most 350"
# The patterns are built from pieces so that this file does not match itself.
up='\.\./shar''ed'
hits "$(grep -nI "$up" "${others[@]}")" "a file refers to a path outside the repository"
history="sess""ion [0-9]|this sess""ion|iss""ue [0-9]|the le""ad"
hits "$(grep -niIE "$history" "${others[@]}")" "development history in a tracked file"
[ "$bad" -eq 0 ] || exit 1
echo "lint.tree: ${#files[@]} files: layering, sizes and wording as docs/architecture.md says"
