#!/bin/sh
# mmdebstrap customize hook of scripts/system-test.sh: makes the bootstrapped root a
# bootable test guest (fixed identity, volatile journal, no login prompts or timers, the
# boot unit enabled).
#   usage: tests/system/image-setup.sh ROOT CONSOLE      (CONSOLE: ttyS0, ttyAMA0)
set -eu
root=$1
console=$2
[ -d "$root/etc/systemd/system" ] || { echo "image-setup: $root is not a systemd root" >&2; exit 1; }
echo gfimu-system-test > "$root/etc/hostname"
# As a Debian installer writes it: localhost resolves (gfimu-mqtt's default broker).
printf '127.0.0.1\tlocalhost\n127.0.1.1\tgfimu-system-test\n::1\tlocalhost ip6-localhost ip6-loopback\n' > "$root/etc/hosts"
# A fixed machine id: no first-boot handling, the same journal namespace every boot.
echo 6766696d7573797374656d7465737431 > "$root/etc/machine-id"
echo 'LABEL=gfimu-root / ext4 rw,noatime 0 1' > "$root/etc/fstab"
mkdir -p "$root/etc/systemd/journald.conf.d"
printf '[Journal]\nStorage=volatile\n' > "$root/etc/systemd/journald.conf.d/volatile.conf"
# The console carries the test's lines only: no getty on it or elsewhere.
for u in serial-getty@.service getty@.service apt-daily.timer apt-daily-upgrade.timer \
         e2scrub_all.timer e2scrub_reap.service fstrim.timer; do
  ln -sf /dev/null "$root/etc/systemd/system/$u"
done
mkdir -p "$root/etc/systemd/system/multi-user.target.wants"
ln -sf /etc/systemd/system/gfimu-system-test.service \
  "$root/etc/systemd/system/multi-user.target.wants/gfimu-system-test.service"
# The packages installed in the guest get their documentation and examples in full.
rm -f "$root/etc/dpkg/dpkg.cfg.d/99mmdebstrap"
echo "image-setup: console $console, boot unit enabled"
