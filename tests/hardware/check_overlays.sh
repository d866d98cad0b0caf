#!/usr/bin/env bash
# The device-tree overlays of config/overlays/, compiled by dtc as a user would
# (dtc -@, no warning allowed), and read back with fdtget: four spidev children at chip
# selects 0-3, four GPIO chip selects, the DRDY pin an input, the base device tree's
# labels as the overlay's fixups, and the Raspberry Pi's pins equal to what
# config/spi-4x-adxl355.yaml and docs/hardware.md name (spidev0.0-0.3, DRDY line 17).
#   usage: tests/hardware/check_overlays.sh SOURCE_DIR
set -euo pipefail
src=${1:?source dir}
fail() { echo "check_overlays: FAIL: $*"; exit 1; }
for t in dtc fdtget; do
  command -v "$t" > /dev/null || fail "$t not found (Debian package device-tree-compiler; scripts/setup-deps.sh test)"
done
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

compile() {  # NAME: config/overlays/NAME.dts -> $work/NAME.dtbo, with no warning
  dtc -@ -I dts -O dtb -o "$work/$1.dtbo" "$src/config/overlays/$1.dts" 2> "$work/$1.err" ||
    fail "dtc $1.dts: $(cat "$work/$1.err")"
  [ ! -s "$work/$1.err" ] || fail "dtc $1.dts warned: $(cat "$work/$1.err")"
}
get() { fdtget "$@" 2> /dev/null || echo "(missing)"; }
expect() {  # WHAT GOT WANT
  [ "$2" = "$3" ] || fail "$1: '$2', want '$3'"
  echo "check_overlays: $1 = $2 ok"
}
spidevs() {  # DTBO NODE: the reg of each spidev child, in order
  local n out=()
  for n in $(fdtget -l "$1" "$2"); do
    case $n in spidev@*) out+=("$(fdtget "$1" "$2/$n" reg)=$(fdtget "$1" "$2/$n" compatible)") ;; esac
  done
  echo "${out[*]}"
}
fixups() { fdtget -p "$1" /__fixups__ | sort | tr '\n' ' ' | sed 's/ $//'; }
four="0=rohm,dh2228fv 1=rohm,dh2228fv 2=rohm,dh2228fv 3=rohm,dh2228fv"

# Raspberry Pi: fragment@0 the chip-select pins, @1 the DRDY pin group, @2 the bus.
rpi=$work/gfimu-rpi-spi0-4cs.dtbo
compile gfimu-rpi-spi0-4cs
expect "rpi spidev children (reg=compatible)" "$(spidevs "$rpi" /fragment@2/__overlay__)" "$four"
# cs-gpios: <&gpio PIN 1> four times; the phandle is a fixup (-1 before the overlay is applied).
expect "rpi cs-gpios" "$(get -t i "$rpi" /fragment@2/__overlay__ cs-gpios)" "-1 8 1 -1 7 1 -1 25 1 -1 24 1"
expect "rpi chip-select pins (output)" \
  "$(get -t i "$rpi" /fragment@0/__overlay__ brcm,pins) / $(get -t i "$rpi" /fragment@0/__overlay__ brcm,function)" \
  "8 7 25 24 / 1"
drdy=/fragment@1/__overlay__/gfimu_drdy_pins
expect "rpi DRDY pin, function, pull" \
  "$(get -t i "$rpi" $drdy brcm,pins) $(get -t i "$rpi" $drdy brcm,function) $(get -t i "$rpi" $drdy brcm,pull)" "17 0 1"
expect "rpi fixups" "$(fixups "$rpi")" "gpio spi0 spi0_cs_pins spi0_pins"
cfg=$src/config/spi-4x-adxl355.yaml
expect "config/spi-4x-adxl355.yaml DRDY line" "$(sed -n 's/.*data_ready: {chip: [^,]*, line: \([0-9]*\)}.*/\1/p' "$cfg")" \
  "$(get -t i "$rpi" $drdy brcm,pins)"
expect "config/spi-4x-adxl355.yaml devices" "$(grep -o 'device: /dev/spidev[0-9.]*' "$cfg" | cut -d' ' -f2 | tr '\n' ' ' | sed 's/ $//')" \
  "/dev/spidev0.0 /dev/spidev0.1 /dev/spidev0.2 /dev/spidev0.3"

# BeagleBone Black: fragment@0 the pin mux, @1 the bus.
bbb=$work/gfimu-bbb-spi0-4cs.dtbo
compile gfimu-bbb-spi0-4cs
expect "bbb spidev children (reg=compatible)" "$(spidevs "$bbb" /fragment@1/__overlay__)" "$four"
expect "bbb cs-gpios" "$(get -t i "$bbb" /fragment@1/__overlay__ cs-gpios)" "-1 5 1 -1 17 1 -1 16 1 -1 19 1"
# conf_gpmc_ben1 (0x078, P9_12): receiver on, pull-down, mode 7 (GPIO1_28).
expect "bbb DRDY pad" "$(get -t x "$bbb" /fragment@0/__overlay__/gfimu-drdy-pins pinctrl-single,pins)" "78 27"
expect "bbb fixups" "$(fixups "$bbb")" "am33xx_pinmux gpio0 gpio1 gpio3 spi0"
echo "check_overlays: both overlays ok"
