# Paper-like unit (Schopp et al., Fig. 1): four triaxial nodes about 5 cm from the
# centre, not coplanar, each node's axes along the body axes. Construction plan only;
# a calibrated unit adds a calibration: block (gfimu-calibrate).
sensors:
  - name: S1
    position: [0.050000, 0.000000, 0.000000]
    axis: [1, 0, 0]
    noise_std: 0.001
  - name: S2
    position: [0.050000, 0.000000, 0.000000]
    axis: [0, 1, 0]
    noise_std: 0.001
  - name: S3
    position: [0.050000, 0.000000, 0.000000]
    axis: [0, 0, 1]
    noise_std: 0.001
  - name: S4
    position: [-0.025000, 0.043301, 0.000000]
    axis: [1, 0, 0]
    noise_std: 0.001
  - name: S5
    position: [-0.025000, 0.043301, 0.000000]
    axis: [0, 1, 0]
    noise_std: 1000
  - name: S6
    position: [-0.025000, 0.043301, 0.000000]
    axis: [0, 0, 1]
    noise_std: 0.001
  - name: S7
    position: [-0.025000, -0.043301, 0.000000]
    axis: [1, 0, 0]
    noise_std: 0.001
  - name: S8
    position: [-0.025000, -0.043301, 0.000000]
    axis: [0, 1, 0]
    noise_std: 0.001
  - name: S9
    position: [-0.025000, -0.043301, 0.000000]
    axis: [0, 0, 1]
    noise_std: 0.001
  - name: S10
    position: [0.000000, 0.000000, 0.050000]
    axis: [1, 0, 0]
    noise_std: 0.001
  - name: S11
    position: [0.000000, 0.000000, 0.050000]
    axis: [0, 1, 0]
    noise_std: 0.001
  - name: S12
    position: [0.000000, 0.000000, 0.050000]
    axis: [0, 0, 1]
    noise_std: 0.001
