#!/usr/bin/env bash
# Builds the Debian packages gfimu and gfimu-tools (debian/) into build-deb/: the .debs,
# the .buildinfo and the .changes, then runs lintian on them and fails on any lintian
# error (warnings are printed). The build runs in a copy of the source (tracked and
# untracked, not ignored, files), so the checkout gets no debian/ build output.
#   usage: scripts/package.sh [ARCH]        (default: the host's, dpkg --print-architecture)
# ARCH other than the host's (arm64, armhf) cross-builds with `dpkg-buildpackage -a ARCH
# -Pcross,nocheck` inside the bookworm root that scripts/dev/cross-root.sh ARCH prepares
# (cross toolchain, :ARCH -dev packages, qemu-user for the man pages, see debian/rules).
# A second run with unchanged sources rebuilds nothing (build-deb/.stamp-ARCH).
# Needs: dpkg-dev debhelper help2man lintian fakeroot and the Build-Depends of
# debian/control (scripts/setup-deps.sh package).
set -euo pipefail

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
host=$(dpkg --print-architecture)
arch=${1:-$host}
out=$repo/build-deb
die() { echo "package: $*" >&2; exit 1; }
case $arch in
  amd64 | arm64 | armhf | i386 | ppc64el | riscv64 | s390x) ;;
  *) die "unknown architecture '$arch' (amd64, arm64, armhf, ...)" ;;
esac
for t in dpkg-buildpackage dpkg-parsechangelog dh lintian fakeroot help2man; do
  command -v "$t" >/dev/null || die "$t not found (scripts/setup-deps.sh package)"
done
version=$(dpkg-parsechangelog -l "$repo/debian/changelog" -S Version)
mkdir -p "$out"

# One build per architecture at a time: the staging folder is a fixed path, so that
# ccache finds the previous build's objects (the compiler flags name the build folder).
exec 9>"$out/.lock-$arch"
flock 9

# The files of the source: git's tracked and untracked-but-not-ignored files that exist.
sources() {
  if git -C "$repo" rev-parse --is-inside-work-tree >/dev/null 2>&1; then
    git -C "$repo" ls-files -z -co --exclude-standard |
      while IFS= read -r -d '' f; do [ -f "$repo/$f" ] && printf '%s\0' "$f"; done
  else
    (cd "$repo" && find . -path './build*' -prune -o -path ./.git -prune -o -type f -print0)
  fi
}
stamp=$out/.stamp-$arch
key=$( (cd "$repo" && sources | sort -z | xargs -0 sha256sum) | sha256sum | cut -d' ' -f1)
changes=$out/gfimu_${version}_$arch.changes
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$key" ] && [ -f "$changes" ]; then
  echo "package: $arch packages of gfimu $version are up to date in $out"
  exit 0
fi
rm -f "$stamp"

stage=${TMPDIR:-/tmp}/gfimu-deb-$arch
root=
cleanup() { rm -rf "$stage"; [ -z "$root" ] || rm -rf "$root/build/gfimu-deb"; }
trap cleanup EXIT
trap 'exit 1' INT TERM
rm -rf "$stage"
src=$stage/gfimu-$version

if [ "$arch" = "$host" ]; then
  mkdir -p "$src"
  (cd "$repo" && sources | tar --null -T - -cf -) | tar -xf - -C "$src"
  echo "package: building gfimu $version for $arch in $src"
  start=$(date +%s)
  # ccache (when installed) through its compiler links; -j2: the machine's two cores.
  [ -d /usr/lib/ccache ] && export PATH=/usr/lib/ccache:$PATH
  (cd "$src" && DEB_BUILD_OPTIONS="parallel=2 ${DEB_BUILD_OPTIONS:-}" nice -n 10 \
    dpkg-buildpackage -b -us -uc) >"$out/build-$arch.log" 2>&1 ||
    { tail -40 "$out/build-$arch.log"; die "dpkg-buildpackage failed (log: $out/build-$arch.log)"; }
  echo "package: built in $(($(date +%s) - start)) s (log: $out/build-$arch.log)"
  results=$stage
else
  [ -x "$repo/scripts/dev/cross-root.sh" ] || die "scripts/dev/cross-root.sh not found: it prepares the $arch build root"
  root=$("$repo/scripts/dev/cross-root.sh" "$arch" | tail -1)
  [ -d "$root/usr/bin" ] || die "scripts/dev/cross-root.sh $arch printed '$root', not a root folder"
  for t in dpkg-buildpackage dh help2man "qemu-$(dpkg-architecture -a"$arch" -qDEB_HOST_GNU_CPU 2>/dev/null)"; do
    [ -x "$root/usr/bin/$t" ] || die "$root lacks /usr/bin/$t (scripts/dev/cross-root.sh $arch)"
  done
  inner=/build/gfimu-deb
  rm -rf "$root$inner"
  mkdir -p "$root$inner/gfimu-$version"
  (cd "$repo" && sources | tar --null -T - -cf -) | tar -xf - -C "$root$inner/gfimu-$version"
  echo "package: cross-building gfimu $version for $arch in $root$inner"
  start=$(date +%s)
  # A mount namespace of its own: /dev and /proc inside the root last as long as the build.
  unshare --mount --pid --fork sh -c '
    root=$1; shift
    mount --rbind /dev "$root/dev" && mount -t proc proc "$root/proc" &&
      exec chroot "$root" "$@"' sh "$root" \
    env -C "$inner/gfimu-$version" DEB_BUILD_OPTIONS="parallel=2 nocheck" \
    nice -n 10 dpkg-buildpackage -b -us -uc -a "$arch" -Pcross,nocheck \
    >"$out/build-$arch.log" 2>&1 ||
    { tail -40 "$out/build-$arch.log"; die "cross dpkg-buildpackage failed (log: $out/build-$arch.log)"; }
  echo "package: built in $(($(date +%s) - start)) s (log: $out/build-$arch.log)"
  results=$root$inner
fi

# Replace this architecture's previous results with the new ones.
rm -f "$out"/gfimu*_"$arch".deb "$out"/gfimu_*_"$arch".buildinfo "$out"/gfimu_*_"$arch".changes
cp "$results"/gfimu*_"$arch".deb "$results"/gfimu_*_"$arch".buildinfo "$results"/gfimu_*_"$arch".changes "$out/"
ls -l "$out"/gfimu*_"$version"_"$arch".*

# lintian on the host for every architecture: errors fail, warnings are shown.
echo "package: lintian $changes"
lintian --fail-on error --tag-display-limit 0 "$changes" ||
  die "lintian reports errors for $changes"
echo "$key" >"$stamp"
echo "package: $arch packages of gfimu $version in $out"
