# gfimu configuration: every key, with its default. Read by gfimud, gfimu-replay,
# gfimu-calibrate and gfimu-sim. Unknown keys are errors (reported as
# "FILE:LINE:COL: key 'a.b': reason"). Units are SI throughout.
# Installed as /etc/gfimu/gfimu.yaml; the service reads that path.

# log_level: trace | debug | info | warn | error | critical | off.   Default: info
# (gfimud --log-level overrides it.)
log_level: info

# sensors (required): at least 12, at most 64 single-axis accelerometers, in the order
# of the log columns' names (columns are matched by name, not position).
#   name:      column name in log CSVs; unique, not "t", no commas
#   position:  [x, y, z] in the body frame, m
#   axis:      sensitive axis in the body frame (normalised on load, must not be zero)
#   noise_std: white measurement noise, m/s^2 (> 0)
# This is the paper-like unit of config/paper-unit.yaml (Schopp et al., Fig. 1): four
# triaxial nodes about 5 cm from the centre, not coplanar.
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

# calibration (optional; default: absent = A from the geometry above, zero offsets).
# Written by gfimu-calibrate (eq. 7): one row of A (12 numbers, the columns of z in
# eq. 2: a_B, dw, wx^2, wy^2, wz^2, wx*wy, wx*wz, wy*wz) and one offset per sensor.
# gfimud reloads it on SIGHUP (validated first; the old one is kept on any error).
# calibration:
#   A:
#     - [1, 0, 0, 0, 0, 0, 0, -0.05, -0.05, 0, 0, 0]   # S1 ... one row per sensor
#   offset: [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]

# filter: UKF tuning (section 3; src/estimation/filter_config.hpp).
filter:
  alpha: 0.5           # sigma-point spread (Merwe scaled sigma points), > 0
  beta: 2.0            # prior-distribution parameter, >= 0 (2 is optimal for Gaussians)
  kappa: 0.0           # secondary scaling; alpha^2 (9 + kappa) must be > 0
  process_noise:       # white-noise densities of eq. 4 (per-step variance q^2 dt)
    a_B: 2.0           # (m/s^2)/sqrt(s): how fast a_B may change, >= 0
    w: 0.0             # (rad/s)/sqrt(s): extra random walk on w beyond eq. 4 (0 = paper)
    dw: 20.0           # (rad/s^2)/sqrt(s): how fast dw may change, >= 0
  initial_std:         # standard deviations around the direct solution (eq. 3) at start
    a_B: 0.5           # m/s^2, > 0
    w: 1.0             # rad/s, > 0
    dw: 5.0            # rad/s^2, > 0
  max_gap: 0.5         # s: a longer gap between samples re-initialises the filter, > 0
  settle_time: 0.2     # s: states this young after (re)initialisation are flagged
                       # "initialising", >= 0

# backend: where samples come from (gfimud only).
backend:
  type: replay         # replay (this release); spi, i2c, can are planned
  # file (required for replay): a log CSV in the core format ("t,<sensor names>...").
  # No default; this path is only an example.
  file: /var/lib/gfimu/sample.csv
  speed: 1.0           # 1 = the log's own timing, k = k times faster, 0 = as fast as
                       # the estimator takes samples (back-pressure, nothing dropped)
  loop: false          # true: start the file again at its end (t keeps increasing);
                       # false: the backend reports "ended" and gfimud stays up
  timeout: 0.5         # s without a sample before STATUS shows the backend "stalled", > 0

# socket: the Unix stream socket clients (gfimuctl) connect to (gfimud only).
# Under systemd socket activation (gfimud.socket) the socket comes from systemd and
# only max_clients applies here.
socket:
  path: /run/gfimu/gfimu.sock
  mode: "0660"         # octal, quoted
  group: ""            # group owning the socket; "" = gfimud's own group
  max_clients: 128     # 1..4096; further connections get an ERROR and are closed

# realtime: scheduling of the estimation thread (gfimud only). Without the privilege
# (CAP_SYS_NICE, CAP_IPC_LOCK or rlimits) gfimud logs one warning and runs normally.
realtime:
  priority: 0          # SCHED_FIFO priority 1..99; 0 = normal scheduling
  cpu: -1              # pin the estimation thread to this CPU; -1 = any
  mlockall: false      # lock all memory (no page faults on the real-time path)

# recording: raw samples to a log CSV in the core format, with size rotation
# (PATH, PATH.1 ... PATH.max_files), off the real-time thread (gfimud only).
# A write error (full disk) stops the recording, shown in STATUS; estimation goes on.
recording:
  # path: /var/lib/gfimu/record.csv   # default: absent = no recording
  max_bytes: 67108864  # rotate before a file exceeds this many bytes (>= 4096; 64 MiB)
  max_files: 8         # rotated files kept, 1..1000
