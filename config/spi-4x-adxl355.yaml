# gfimud on four ADXL355 on one SPI bus (spidev), one data-ready line (libgpiod).
# Wiring: chip k on SPI0 chip select k (/dev/spidev0.k), SPI mode 0, up to 10 MHz; the
# DRDY pin of chip 0 on GPIO 17 of gpiochip0 (a Raspberry Pi 4 with the overlay
# config/overlays/gfimu-rpi-spi0-4cs.dts; docs/hardware.md has the wiring table and the
# Pi 5 and BeagleBone settings). With 'sync: internal' each chip runs on its own
# oscillator and their samples drift apart by up to a period; 'gfimuctl timing' shows it.
# A common SYNC line (and clock) driven by the SBC keeps them together: docs/hardware.md,
# "Synchronising the chips".
# Chip axis -> sensor of 'sensors:'; a leading '-' means the chip axis points opposite.
sensors:
  - name: S1
    position: [0.050000, 0.000000, 0.000000]
    axis: [1, 0, 0]
    noise_std: 0.05
  - name: S2
    position: [0.050000, 0.000000, 0.000000]
    axis: [0, 1, 0]
    noise_std: 0.05
  - name: S3
    position: [0.050000, 0.000000, 0.000000]
    axis: [0, 0, 1]
    noise_std: 0.05
  - name: S4
    position: [-0.025000, 0.043301, 0.000000]
    axis: [1, 0, 0]
    noise_std: 0.05
  - name: S5
    position: [-0.025000, 0.043301, 0.000000]
    axis: [0, 1, 0]
    noise_std: 0.05
  - name: S6
    position: [-0.025000, 0.043301, 0.000000]
    axis: [0, 0, 1]
    noise_std: 0.05
  - name: S7
    position: [-0.025000, -0.043301, 0.000000]
    axis: [1, 0, 0]
    noise_std: 0.05
  - name: S8
    position: [-0.025000, -0.043301, 0.000000]
    axis: [0, 1, 0]
    noise_std: 0.05
  - name: S9
    position: [-0.025000, -0.043301, 0.000000]
    axis: [0, 0, 1]
    noise_std: 0.05
  - name: S10
    position: [0.000000, 0.000000, 0.050000]
    axis: [1, 0, 0]
    noise_std: 0.05
  - name: S11
    position: [0.000000, 0.000000, 0.050000]
    axis: [0, 1, 0]
    noise_std: 0.05
  - name: S12
    position: [0.000000, 0.000000, 0.050000]
    axis: [0, 0, 1]
    noise_std: 0.05
backend:
  type: spi
  rate: 1000          # Hz: ADXL355 ODR (4000 / 2^k) and the timer without data_ready
  range_g: 2          # 2, 4 or 8
  fifo: false         # read FIFO_DATA instead of XDATA
  sync: internal      # internal | external | external_interpolated (ADXL355 SYNC.EXT_SYNC)
  ext_clk: false      # the chips' clock from a common line on INT2 (SYNC.EXT_CLK); external needs it
  recheck: 1.0        # s between configuration-table checks
  data_ready: {chip: /dev/gpiochip0, line: 17}
  spi: {mode: 0, speed_hz: 5000000, bits: 8}
  # A node may name its chip's own DRDY line, drdy: {chip: /dev/gpiochip0, line: 27}: its
  # edges then time that chip's readings exactly (the line of data_ready: this chip drives it).
  nodes:
    - {device: /dev/spidev0.0, axes: {x: S1, y: S2, z: S3}}
    - {device: /dev/spidev0.1, axes: {x: S4, y: S5, z: S6}}
    - {device: /dev/spidev0.2, axes: {x: S7, y: S8, z: S9}}
    - {device: /dev/spidev0.3, axes: {x: S10, y: S11, z: S12}}
socket:
  path: /run/gfimu/gfimu.sock
  mode: "0660"
  group: gfimu
