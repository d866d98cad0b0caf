# Shared by the CLI tests (sourced): a scratch directory removed on exit, and the
# ok/bad/expect tally that finish() turns into the exit status.
#   usage: . lib.sh NAME   (the scratch directory is $W, /tmp/gfimu-NAME-XXXXXX)
W=$(mktemp -d "/tmp/gfimu-$1-XXXXXX"); trap 'rm -rf "$W"' EXIT
fails=0 passes=0
ok() { passes=$((passes + 1)); echo "ok   $1"; }
bad() { fails=$((fails + 1)); echo "FAIL $1"; }
expect() { if eval "$2"; then ok "$1"; else bad "$1"; fi; }
finish() {
  echo "$passes passed, $fails failed"
  [ "$fails" = 0 ] && [ "$passes" -gt 0 ]
}
