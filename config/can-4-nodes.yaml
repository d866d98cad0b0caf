# gfimud on four CAN accelerometer nodes (SocketCAN). The daemon sends a SYNC frame
# (id 0x080, one counter byte 1..240) at 'rate'; every node answers with one frame of
# three int16 axes (little endian, 1 mg = 0.00980665 m/s^2 per bit) and the echoed
# counter in byte 6. Epochs are assembled by counter; a node missing for
# 'epoch_timeout' drops the epoch. Each node's readings are timed by its frame's kernel
# receive time after the epoch's first frame ('gfimuctl timing').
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
  type: can
  interface: can0
  rate: 250
  sync: {id: 0x080}
  epoch_timeout: 0.01
  nodes:
    - id: 0x181
      counter: {start: 48, length: 8}
      signals:
        - {sensor: S1, start: 0, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665}
        - {sensor: S2, start: 16, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665}
        - {sensor: S3, start: 32, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665}
    - id: 0x182
      counter: {start: 48, length: 8}
      signals:
        - {sensor: S4, start: 0, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665}
        - {sensor: S5, start: 16, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665}
        - {sensor: S6, start: 32, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665}
    - id: 0x183
      counter: {start: 48, length: 8}
      signals:
        - {sensor: S7, start: 0, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665}
        - {sensor: S8, start: 16, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665}
        - {sensor: S9, start: 32, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665}
    - id: 0x184
      counter: {start: 48, length: 8}
      signals:
        - {sensor: S10, start: 0, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665}
        - {sensor: S11, start: 16, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665}
        - {sensor: S12, start: 32, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665}
socket:
  path: /run/gfimu/gfimu.sock
