# gfimud on four ADXL355 on two I2C buses (i2c-dev): two chips per bus at the two
# addresses the ASEL pin selects (0x1D low, 0x53 high). Without a data-ready line the
# chips are polled at 'rate', one after another: each chip's readings are timed by its own
# transfer (at 400 kHz about 250 us a chip; 'gfimuctl timing'). On a Raspberry Pi: I2C1
# (/dev/i2c-1) and I2C3 or i2c-gpio as bus 3 (/dev/i2c-3); docs/hardware.md has the wiring.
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
  type: i2c
  rate: 500
  range_g: 4
  sync: internal      # internal | external | external_interpolated (docs/hardware.md)
  nodes:
    - {device: /dev/i2c-1, address: 0x1d, axes: {x: S1, y: S2, z: S3}}
    - {device: /dev/i2c-1, address: 0x53, axes: {x: S4, y: S5, z: S6}}
    - {device: /dev/i2c-3, address: 0x1d, axes: {x: S7, y: S8, z: S9}}
    - {device: /dev/i2c-3, address: 0x53, axes: {x: -S10, y: -S11, z: S12}}
socket:
  path: /run/gfimu/gfimu.sock
