#!/usr/bin/env bash
# ctest install.tree: `cmake --install` of the daemon and tools components into DESTDIR
# staging trees, for prefix /usr and /usr/local, and the FHS paths of what lands there:
# the configs in SYSCONFDIR/gfimu (/etc for prefix /usr), the programs in bin (no
# gfimu-bench), a unit whose ExecStart= is the installed gfimud and whose --config and
# Documentation= targets are in the tree, the sysusers, tmpfiles and udev files, the Python
# package gfimu in lib/python3/dist-packages (importable from there), gfimu-plot and gfimu-web
# running from there (--help) and gfimu-web.service in the tools component. The two
# components together hold every installed file, and neither holds the other's programs.
# MAN_PAGES is the build's GFIMU_MAN_PAGES: OFF (no help2man when CMake configured) checks
# everything else, then exits 77 (skipped) naming the unchecked man: links.
# UNIT_DIR, UDEV_DIR and SYSCONFDIR are the build's GFIMU_SYSTEMD_UNIT_DIR,
# GFIMU_UDEV_RULES_DIR and CMAKE_INSTALL_SYSCONFDIR: relative ones follow the prefix,
# absolute ones (as debian/rules sets) stay.
#   usage: tests/install/check_install.sh BUILD_DIR MAN_PAGES UNIT_DIR UDEV_DIR SYSCONFDIR
set -euo pipefail
usage="usage: check_install.sh BUILD_DIR MAN_PAGES UNIT_DIR UDEV_DIR SYSCONFDIR"
build=${1:?$usage}
man=${2:?$usage}
unit_dir=${3:?$usage}
udev_dir=${4:?$usage}
sysconfdir=${5:?$usage}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
bad=0
fail() { echo "install.tree: FAIL: $*"; bad=1; }
ok() { echo "install.tree: $*"; }

programs=(gfimud gfimuctl gfimu-replay gfimu-calibrate gfimu-sim gfimu-cansim gfimu-plot gfimu-web gfimu-mqtt)
configs=(gfimu.yaml paper-unit.yaml spi-4x-adxl355.yaml i2c-4x-adxl355.yaml can-4-nodes.yaml)
man_unchecked=()

# install DESTDIR PREFIX [COMPONENT]: one cmake --install; its file list on stdout.
install() {
  local dest=$1 prefix=$2
  shift 2
  local args=()
  [ $# -eq 0 ] || args=(--component "$1")
  DESTDIR=$dest cmake --install "$build" --prefix "$prefix" "${args[@]}" >"$work/log" 2>&1 ||
    { cat "$work/log"; echo "install.tree: FAIL: cmake --install --prefix $prefix ${args[*]}"; exit 1; }
}
list() { (cd "$1" && find . \( -type f -o -type l \) | sed 's#^\.##' | sort); }
# under PREFIX DIR: DIR as installed for PREFIX.
under() { case $2 in /*) echo "$2" ;; *) echo "$1/$2" ;; esac; }

# check PREFIX SYSCONFDIR: both components into one tree, and what must be there.
check() {
  local prefix=$1 etc=$2 d=$work/tree${1//\//_}
  install "$d.daemon" "$prefix" daemon
  install "$d.tools" "$prefix" tools
  install "$d" "$prefix" daemon
  install "$d" "$prefix" tools
  install "$d.mqtt" "$prefix" mqtt
  install "$d" "$prefix" mqtt
  install "$d.all" "$prefix"
  # The mqtt component (package gfimu-mqtt): the bridge and its unit, naming this prefix.
  [ -x "$d.mqtt$prefix/bin/gfimu-mqtt" ] || fail "component mqtt lacks gfimu-mqtt"
  [ ! -e "$d.daemon$prefix/bin/gfimu-mqtt" ] && [ ! -e "$d.tools$prefix/bin/gfimu-mqtt" ] ||
    fail "component daemon or tools holds gfimu-mqtt"
  grep -q "^ExecStart=$prefix/bin/gfimu-mqtt " "$d.mqtt$(under "$prefix" "$unit_dir")/gfimu-mqtt.service" ||
    fail "component mqtt: gfimu-mqtt.service missing or its ExecStart is not $prefix/bin/gfimu-mqtt"
  list "$d" >"$work/components"
  list "$d.all" >"$work/all"
  diff -u "$work/components" "$work/all" >"$work/diff" ||
    { fail "prefix $prefix: a plain install differs from daemon + tools + mqtt (an install rule without COMPONENT?)"; cat "$work/diff"; }

  for c in "${configs[@]}"; do
    [ -f "$d$etc/gfimu/$c" ] || fail "prefix $prefix: $etc/gfimu/$c not installed"
  done
  local stray
  stray=$(list "$d" | grep -E '^/usr(/local)?/etc/|^/etc/' | grep -v "^$etc/gfimu/" || true)
  [ -z "$stray" ] || fail "prefix $prefix: files outside $etc/gfimu in an etc: $stray"
  [ "$(find "$d$etc/gfimu" -name '*.yaml' | wc -l)" -eq ${#configs[@]} ] || fail "prefix $prefix: $etc/gfimu has other yaml files"
  for p in "${programs[@]}"; do
    [ -x "$d$prefix/bin/$p" ] || fail "prefix $prefix: $prefix/bin/$p not installed"
  done
  local extra
  extra=$(ls "$d$prefix/bin" | grep -vxF -f <(printf '%s\n' "${programs[@]}") || true)
  [ -z "$extra" ] || fail "prefix $prefix: unexpected programs in $prefix/bin: $extra"
  [ ! -e "$d$prefix/bin/gfimu-bench" ] || fail "prefix $prefix: gfimu-bench installed (a developer benchmark)"
  [ ! -e "$d.tools$prefix/bin/gfimud" ] || fail "component tools holds gfimud"
  [ -x "$d.daemon$prefix/bin/gfimud" ] || fail "component daemon lacks gfimud"
  for p in gfimuctl gfimu-replay gfimu-calibrate gfimu-sim gfimu-cansim gfimu-plot gfimu-web; do
    [ ! -e "$d.daemon$prefix/bin/$p" ] || fail "component daemon holds $p"
    [ -x "$d.tools$prefix/bin/$p" ] || fail "component tools lacks $p"
  done

  local units rules
  units=$(under "$prefix" "$unit_dir")
  rules=$(under "$prefix" "$udev_dir")
  local unit=$d$units/gfimud.service
  [ -f "$unit" ] && [ -f "$d$units/gfimud.socket" ] ||
    { fail "prefix $prefix: gfimud.service/.socket not in $units"; return; }
  if grep -n '@[A-Za-z_]*@' "$unit"; then fail "prefix $prefix: placeholders left in gfimud.service"; fi
  local exec cfg
  read -r exec _ cfg _ < <(sed -n 's/^ExecStart=//p' "$unit")
  [ "$exec" = "$prefix/bin/gfimud" ] || fail "prefix $prefix: ExecStart=$exec, want $prefix/bin/gfimud"
  [ -x "$d$exec" ] || fail "prefix $prefix: ExecStart=$exec is not an installed program"
  [ "$cfg" = "$etc/gfimu/gfimu.yaml" ] && [ -f "$d$cfg" ] || fail "prefix $prefix: --config $cfg, want the installed $etc/gfimu/gfimu.yaml"
  ok "prefix $prefix: ExecStart=$exec --config $cfg"
  local doc n=0
  for doc in $(sed -n 's/^Documentation=//p' "$unit"); do
    n=$((n + 1))
    case $doc in
      man:*)
        # man:NAME(SECTION) -> share/man/manSECTION/NAME.SECTION
        local name=${doc#man:} sec
        sec=${name##*(}; sec=${sec%)}; name=${name%(*}
        if [ "$man" = OFF ]; then
          man_unchecked+=("$doc")
        else
          [ -f "$d$prefix/share/man/man$sec/$name.$sec" ] || fail "prefix $prefix: Documentation=$doc: no $prefix/share/man/man$sec/$name.$sec"
        fi
        ;;
      file:*) [ -f "$d${doc#file:}" ] || fail "prefix $prefix: Documentation=$doc is not installed" ;;
      *) fail "prefix $prefix: Documentation=$doc: neither man: nor file:" ;;
    esac
  done
  [ "$n" -ge 2 ] || fail "prefix $prefix: want a man page and an installed document in Documentation="
  if [ "$man" != OFF ]; then
    for p in gfimud.8 gfimuctl.1 gfimu-replay.1 gfimu-calibrate.1 gfimu-sim.1 gfimu-cansim.1 gfimu-plot.1 gfimu-web.1; do
      [ -f "$d$prefix/share/man/man${p##*.}/$p" ] || fail "prefix $prefix: man page $p not installed"
    done
    grep -q '^\.TH GFIMUD "8"' "$d$prefix/share/man/man8/gfimud.8" 2>/dev/null || fail "prefix $prefix: gfimud.8 is not a section-8 page"
  fi

  grep -q '^u gfimu ' "$d$prefix/lib/sysusers.d/gfimu.conf" 2>/dev/null || fail "prefix $prefix: lib/sysusers.d/gfimu.conf lacks the gfimu user"
  grep -q '^d /run/gfimu ' "$d$prefix/lib/tmpfiles.d/gfimu.conf" 2>/dev/null || fail "prefix $prefix: lib/tmpfiles.d/gfimu.conf lacks /run/gfimu"
  grep -q 'SUBSYSTEM=="spidev"' "$d$rules/60-gfimu.rules" 2>/dev/null || fail "prefix $prefix: $rules/60-gfimu.rules missing"
  [ -f "$d$prefix/share/doc/gfimu/examples/gfimud-can.conf" ] || fail "prefix $prefix: share/doc/gfimu/examples/gfimud-can.conf missing"
  # The Python package, in the tools component, where Debian's python3 looks; imported
  # from there (from $work, so that nothing else on the path holds a gfimu).
  local py=$prefix/lib/python3/dist-packages
  [ -f "$d.tools$py/gfimu/__init__.py" ] || fail "component tools lacks the Python package $py/gfimu"
  [ ! -e "$d.daemon$py/gfimu" ] || fail "component daemon holds the Python package"
  (cd "$work" && PYTHONPATH=$d$py python3 -s -B -c \
    'import sys, gfimu; sys.exit(gfimu.__file__ != sys.argv[1] + "/gfimu/__init__.py")' "$d$py") ||
    fail "prefix $prefix: PYTHONPATH=$py python3 -c 'import gfimu' does not import the installed package"
  # gfimu-plot and gfimu-web run from the install: --help (no matplotlib needed), the
  # page's assets beside gfimu.web, and gfimu-web.service in the tools component.
  for p in gfimu-plot gfimu-web; do
    (cd "$work" && PYTHONDONTWRITEBYTECODE=1 "$d$prefix/bin/$p" --help >"$work/help" 2>&1) && grep -q "^usage: $p" "$work/help" ||
      { fail "prefix $prefix: $prefix/bin/$p --help fails from the install:"; cat "$work/help"; }
  done
  for a in index.html app.js style.css; do
    [ -f "$d.tools$py/gfimu/web/$a" ] || fail "component tools lacks the dashboard's $py/gfimu/web/$a"
  done
  local web=$d.tools$(under "$prefix" "$unit_dir")/gfimu-web.service
  [ -f "$web" ] || fail "component tools lacks gfimu-web.service in $(under "$prefix" "$unit_dir")"
  [ ! -e "$d.daemon$(under "$prefix" "$unit_dir")/gfimu-web.service" ] || fail "component daemon holds gfimu-web.service"
  [ -f "$web" ] && { read -r exec _ < <(sed -n 's/^ExecStart=//p' "$web"); [ "$exec" = "$prefix/bin/gfimu-web" ]; } ||
    fail "prefix $prefix: gfimu-web.service ExecStart=$exec, want $prefix/bin/gfimu-web"
  ok "prefix $prefix: $(wc -l <"$work/all") files, configs in $etc/gfimu"
}

# GNUInstallDirs: SYSCONFDIR etc is /etc for prefix /usr, PREFIX/etc otherwise.
case $sysconfdir in
  /*) check /usr "$sysconfdir"; check /usr/local "$sysconfdir" ;;
  *) check /usr "/$sysconfdir"; check /usr/local "/usr/local/$sysconfdir" ;;
esac
[ "$bad" -eq 0 ] || exit 1
if [ ${#man_unchecked[@]} -gt 0 ]; then
  echo "install.tree: SKIPPED the man pages: built without help2man (GFIMU_MAN_PAGES=OFF); unchecked: ${man_unchecked[*]} (Debian package help2man, then reconfigure)"
  exit 77
fi
ok "every check passed"
