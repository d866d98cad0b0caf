#!/bin/sh
# mmdebstrap setup hook of scripts/system-test.sh, before any package is installed: the
# guest's initramfs carries only what mounts its root (ext4 on virtio-blk, PCI or MMIO),
# which keeps it small and quick to make and to boot under TCG.
#   usage: tests/system/initramfs-setup.sh ROOT
set -eu
root=$1
mkdir -p "$root/etc/initramfs-tools/conf.d" "$root/usr/share/initramfs-tools/modules.d"
echo MODULES=list > "$root/etc/initramfs-tools/conf.d/gfimu-system-test"
printf '%s\n' virtio_pci virtio_mmio virtio_blk ext4 crc32c_generic \
  > "$root/usr/share/initramfs-tools/modules.d/gfimu-system-test"
