#!/bin/sh
# Sanity checks of the guest's devices with stock tools only (busybox sh).
#   usage: tests/kernel/guest/sanity.sh CHECK
# Uses the GFIMU_KT_* variables exported by the guest init.
set -u
check=${1:?check name}

fail() { echo "sanity $check: FAIL: $*"; exit 1; }
expect() {  # expect WHAT GOT WANT
  [ "$2" = "$3" ] || fail "$1: got '$2', want '$3'"
  echo "sanity $check: $1 = '$2' ok"
}

# 3 hex bytes (DATA3 DATA2 DATA1) of the 20-bit value V, as spi_xfer prints them
enc20() {  # enc20 V [LOWBITS]
  awk -v v="$1" -v lo="${2:-0}" 'BEGIN { u = v; if (u < 0) u += 1048576;
    printf "%02x %02x %02x", int(u / 4096) % 256, int(u / 16) % 256, (u % 16) * 16 + lo }'
}
# raw(c, axis, k) of the gfimu_spi_adxl355 formula
raw() {
  awk -v c="$1" -v a="$2" -v k="$3" 'BEGIN { b = (3 * c + a + 1) * 1000 + 7 * k;
    if (a == 1) b = -b; m = (b + 524288) % 1048576; if (m < 0) m += 1048576; print m - 524288 }'
}
sample() {  # expected 9 bytes of XDATA3..ZDATA1 for chip C at sample K
  echo "$(enc20 "$(raw "$1" 0 "$2")") $(enc20 "$(raw "$1" 1 "$2")") $(enc20 "$(raw "$1" 2 "$2")")"
}

case $check in
spidev-ids)
  set -- $GFIMU_KT_SPIDEV
  [ $# = 4 ] || fail "want 4 spidev nodes, have [$GFIMU_KT_SPIDEV]"
  for d in "$@"; do
    expect "$d ids" "$(spi_xfer "$d" r 00 4)" "ad 1d ed 01"
    expect "$d raw full-duplex" "$(spi_xfer "$d" 01 00 00 00)" "00 ad 1d ed"
    expect "$d RANGE/POWER_CTL" "$(spi_xfer "$d" r 2c 2)" "81 01"
  done
  ;;
spidev-data)
  c=0
  for d in $GFIMU_KT_SPIDEV; do
    echo 0 > "$GFIMU_KT_SPI_DEBUGFS/cs$c/k" || fail "debugfs k"
    expect "$d sample 0" "$(spi_xfer "$d" r 08 9)" "$(sample $c 0)"
    expect "$d sample 1, address and data in 2 transfers" "$(spi_xfer -2 "$d" r 08 9)" "$(sample $c 1)"
    expect "$d sample 2 X only" "$(spi_xfer "$d" r 08 3)" "$(sample $c 2 | cut -c1-8)"
    # a read that does not start at XDATA3 does not advance k
    expect "$d Y of sample 3" "$(spi_xfer "$d" r 0b 3)" "$(sample $c 3 | cut -c10-17)"
    expect "$d k" "$(cat "$GFIMU_KT_SPI_DEBUGFS/cs$c/k")" 3
    c=$((c + 1))
  done
  d=${GFIMU_KT_SPIDEV%% *}
  # wrap-around near the 20-bit limit: k = 74757 gives X = 1000 + 523299 = 524299 -> -524277
  echo 74757 > "$GFIMU_KT_SPI_DEBUGFS/cs0/k"
  expect "wrap X" "$(raw 0 0 74757)" -524277
  expect "$d wrapped sample" "$(spi_xfer "$d" r 08 9)" "$(sample 0 74757)"
  echo "1 -1 -524288" > "$GFIMU_KT_SPI_DEBUGFS/cs0/raw"
  expect "$d fixed raw" "$(spi_xfer "$d" r 08 9)" "00 00 10 ff ff f0 80 00 00"
  echo auto > "$GFIMU_KT_SPI_DEBUGFS/cs0/raw"
  ;;
spidev-regs)
  d=${GFIMU_KT_SPIDEV%% *}
  spi_xfer "$d" w 2c 03 > /dev/null || fail "write RANGE"
  spi_xfer "$d" w 2d 00 > /dev/null || fail "write POWER_CTL"
  spi_xfer "$d" w 28 05 > /dev/null || fail "write FILTER"
  expect "RANGE..POWER_CTL after write" "$(spi_xfer "$d" r 2c 2)" "03 00"
  expect "FILTER" "$(spi_xfer "$d" r 28 1)" "05"
  expect "STATUS measuring" "$(spi_xfer "$d" r 04 1)" "01"
  expect "TEMP2 TEMP1" "$(spi_xfer "$d" r 06 2)" "07 5d"
  spi_xfer "$d" w 00 00 > /dev/null
  expect "DEVID_AD is read-only" "$(spi_xfer "$d" r 00 1)" "ad"
  spi_xfer "$d" w 2f 52 > /dev/null || fail "write RESET"
  expect "RANGE..POWER_CTL after reset" "$(spi_xfer "$d" r 2c 2)" "81 01"
  expect "FILTER after reset" "$(spi_xfer "$d" r 28 1)" "00"
  expect "STATUS standby" "$(spi_xfer "$d" r 04 1)" "00"
  grep -q '^resets 1$' "$GFIMU_KT_SPI_DEBUGFS/cs0/stats" || fail "stats: $(cat "$GFIMU_KT_SPI_DEBUGFS/cs0/stats")"
  echo "0x00 0x12" > "$GFIMU_KT_SPI_DEBUGFS/cs1/poke"
  set -- $GFIMU_KT_SPIDEV
  expect "$2 poked DEVID_AD" "$(spi_xfer "$2" r 00 1)" "12"
  spi_xfer "$2" w 2f 52 > /dev/null
  expect "$2 DEVID_AD after reset" "$(spi_xfer "$2" r 00 1)" "ad"
  ;;
spidev-fifo)
  set -- $GFIMU_KT_SPIDEV
  d=$3
  echo 10 > "$GFIMU_KT_SPI_DEBUGFS/cs2/k"
  expect "FIFO_ENTRIES" "$(spi_xfer "$d" r 05 1)" "0c"   # fifo_level 4 -> 12 entries
  got=$(spi_xfer "$d" r 11 9)
  # sample 10 of chip 2, with the X-axis marker (bit 0 of X's third byte)
  want="$(enc20 "$(raw 2 0 10)" 1) $(enc20 "$(raw 2 1 10)") $(enc20 "$(raw 2 2 10)")"
  expect "FIFO sample 10" "$got" "$want"
  expect "FIFO_ENTRIES after 3" "$(spi_xfer "$d" r 05 1)" "09"
  expect "k after a FIFO sample" "$(cat "$GFIMU_KT_SPI_DEBUGFS/cs2/k")" 11
  spi_xfer "$d" r 11 27 > /dev/null
  expect "FIFO empty" "$(spi_xfer "$d" r 11 3)" "00 00 02"
  expect "FIFO refilled" "$(spi_xfer "$d" r 05 1)" "0c"
  ;;
i2c-ids)
  [ -c "$GFIMU_KT_I2C" ] || fail "no $GFIMU_KT_I2C"
  bus=${GFIMU_KT_I2C#/dev/i2c-}
  expect DEVID_AD "$(i2cget -y "$bus" "$GFIMU_KT_I2C_ADDR" 0x00 b)" 0xad
  expect DEVID_MST "$(i2cget -y "$bus" "$GFIMU_KT_I2C_ADDR" 0x01 b)" 0x1d
  expect PARTID "$(i2cget -y "$bus" "$GFIMU_KT_I2C_ADDR" 0x02 b)" 0xed
  expect RANGE "$(i2cget -y "$bus" "$GFIMU_KT_I2C_ADDR" 0x2c b)" 0x81
  expect "XDATA block" "$(i2cget -y "$bus" "$GFIMU_KT_I2C_ADDR" 0x08 i 9)" \
    "0x00 0x3e 0x80 0xff 0x83 0x00 0x00 0xbb 0x80"
  i2cset -y "$bus" "$GFIMU_KT_I2C_ADDR" 0x0f 0x12 b || fail i2cset
  expect "fed ZDATA2" "$(i2cget -y "$bus" "$GFIMU_KT_I2C_ADDR" 0x0f b)" 0x12
  i2cset -y "$bus" "$GFIMU_KT_I2C_ADDR" 0x0f 0xbb b
  expect "second chip PARTID" "$(i2cget -y "$bus" "$GFIMU_KT_I2C_ADDR2" 0x02 b)" 0xed
  expect "second chip XDATA block" "$(i2cget -y "$bus" "$GFIMU_KT_I2C_ADDR2" 0x08 i 9)" \
    "0x00 0xfa 0x00 0xfe 0xc7 0x80 0x01 0x77 0x00"
  # i2c-stub is SMBus-only: plain I2C messages (I2C_RDWR) are refused
  if i2ctransfer -y "$bus" w1@"$GFIMU_KT_I2C_ADDR" 0x00 r3 2>&1; then
    echo "sanity $check: note: I2C_RDWR works on $GFIMU_KT_I2C"
  else
    echo "sanity $check: note: I2C_RDWR refused on $GFIMU_KT_I2C (expected for i2c-stub)"
  fi
  ;;
gpio-edge)
  [ -c "$GFIMU_KT_GPIOCHIP" ] || fail "no $GFIMU_KT_GPIOCHIP"
  gpiodetect
  echo pull-down > "$GFIMU_KT_GPIO_PULL" || fail "write $GFIMU_KT_GPIO_PULL"
  expect "line value" "$(gpioget "$GFIMU_KT_GPIOCHIP" "$GFIMU_KT_GPIO_LINE")" 0
  gpiomon -n 1 -r -F 'EDGE %e %o %s.%n' "$GFIMU_KT_GPIOCHIP" "$GFIMU_KT_GPIO_LINE" > /tmp/gpiomon.out 2>&1 &
  pid=$!
  i=0
  while kill -0 $pid 2>/dev/null && [ $i -lt 50 ]; do
    echo pull-up > "$GFIMU_KT_GPIO_PULL"; sleep 0.1
    echo pull-down > "$GFIMU_KT_GPIO_PULL"; sleep 0.1
    i=$((i + 1))
  done
  kill $pid 2>/dev/null
  wait $pid
  cat /tmp/gpiomon.out
  grep -q "^EDGE 1 $GFIMU_KT_GPIO_LINE " /tmp/gpiomon.out || fail "no rising edge seen"
  ;;
vcan-loop)
  ip -details link show "$GFIMU_KT_CAN" | grep -q vcan || fail "$GFIMU_KT_CAN is not a vcan link"
  candump -n 1 -L "$GFIMU_KT_CAN" > /tmp/candump.out 2>&1 &
  pid=$!
  i=0
  while kill -0 $pid 2>/dev/null && [ $i -lt 50 ]; do
    cansend "$GFIMU_KT_CAN" 123#DEADBEEF; sleep 0.1; i=$((i + 1))
  done
  kill $pid 2>/dev/null
  wait $pid
  cat /tmp/candump.out
  grep -q "$GFIMU_KT_CAN 123#DEADBEEF" /tmp/candump.out || fail "frame not received"
  ;;
unit-devices)
  # Every DeviceAllow=char-CLASS of the shipped unit names a class that the guest's real
  # drivers register in /proc/devices (spidev registers "spi", i2c-dev "i2c", gpiolib
  # "gpiochip"); systemd matches the class by that name, so a wrong one allows nothing.
  classes=$(sed -n 's/^DeviceAllow=char-\([^ ]*\).*/\1/p' systemd/gfimud.service.in)
  [ -n "$classes" ] || fail "no DeviceAllow=char-... in systemd/gfimud.service.in"
  for c in $classes; do
    awk -v c="$c" '/^Block devices:/ { exit } $2 == c { found = 1 } END { exit !found }' /proc/devices ||
      fail "DeviceAllow=char-$c: no character device class '$c' in /proc/devices: $(awk 'NR > 1 && NF == 2 { printf "%s ", $2 }' /proc/devices)"
    echo "sanity $check: char-$c is registered ok"
  done
  ;;
*)
  fail "unknown check"
  ;;
esac
echo "sanity $check: ok"
