#!/usr/bin/env bash
# Puts the sources of the kernel tier's out-of-tree modules in DIR: gpio-sim (with the
# irq_sim it needs, from linux-source-6.1) and the emulated-ADXL355 SPI controller
# (tests/kernel/modules), with their Kbuild; then `make -C HEADERS M=DIR modules` builds
# them. Used by tests/kernel/run-guest.sh and scripts/system-test.sh.
#   usage: tests/kernel/module-sources.sh LINUX_SOURCE_TAR DIR
# Exit status: 0, or 1 with the reason (a member missing from the tarball, the patch
# not applying).
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: $0 LINUX_SOURCE_TAR DIR" >&2; exit 2; }
tarball=$1 dir=$2
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
mkdir -p "$dir/src"
tar -xJf "$tarball" -C "$dir/src" --strip-components=1 \
  linux-source-6.1/drivers/gpio/gpio-sim.c linux-source-6.1/drivers/gpio/gpiolib.h linux-source-6.1/kernel/irq/irq_sim.c
cp "$dir/src/drivers/gpio/gpio-sim.c" "$dir/gpio-sim-core.c"
cp "$dir/src/drivers/gpio/gpiolib.h" "$dir/gpiolib.h"
# irq_to_desc is not exported to modules: generic_handle_irq does the same here.
sed 's/handle_simple_irq(irq_to_desc(irqnum));/generic_handle_irq(irqnum);/' \
  "$dir/src/kernel/irq/irq_sim.c" > "$dir/irq_sim.c"
rm -rf "$dir/src"
grep -q 'generic_handle_irq(irqnum);' "$dir/irq_sim.c" || { echo "$0: the irq_sim.c patch did not apply" >&2; exit 1; }
cp "$here/modules/gfimu_spi_adxl355.c" "$here/modules/Kbuild" "$dir/"
