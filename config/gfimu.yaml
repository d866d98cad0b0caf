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
#   delay:     optional, default 0: when the sensor's readings are taken, s after the
#              sample's t, beyond what the backend measures (its chip's read-out order,
#              a filter's group delay), |delay| <= 0.01. With filter.align each sensor is
#              interpolated to one instant: the sample's t, or t + the most negative delay
#              if one is < 0 (docs/filter.md, "Sample instants")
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
  model: gfimu         # gfimu | paper. paper: eq. 4 as published, every extension below
                       # off, process_noise a_B 2.0 and dw 5.0 (the paper filter's own
                       # table-tuned defaults); keys given here still override them
  integration: trapezoid  # euler | trapezoid | white_jerk: how w integrates dw. euler is
                       # eq. 4 (backward Euler); trapezoid the same rank-one noise with the
                       # trapezoid rule's gain; white_jerk continuous white jerk (docs/filter.md)
  rotating_a: true     # a_B rotates with the body (da/dt = a x w) instead of eq. 4's constant
  linear_accel:        # a_B = g_B + a_lin: only g_B rotates, a_lin (the body's linear
                       # acceleration) is three more states that revert to zero; false for
                       # the 9-state filter (docs/filter.md, "Linear acceleration")
    enabled: true
    tau: 0.3           # s: how long a linear acceleration persists, > 0
    std: 0.7           # m/s^2: its typical size at rest, > 0
    burst: 1.5         # m/s^2: its driving noise grows by 1 + |a_lin|^2 / burst^2 while
                       # the body accelerates (movements come in bursts); 0 = constant, >= 0
  adaptive: true       # innovation-adaptive a_B and dw noise; or a mapping:
                       # {enabled: true, tau: 0.03 (s, > 0), max: 100 (>= 1), dw: true}
  keep_sign: true      # a re-initialisation by the divergence test keeps the sign of w;
                       # or {enabled: true, margin: 20 (summed NIS by which the mirrored
                       # sign must fit better over settle_time to win, >= 0)}
  alpha: 0.5           # sigma-point spread (Merwe scaled sigma points), > 0
  beta: 2.0            # prior-distribution parameter, >= 0 (2 is optimal for Gaussians)
  kappa: 0.0           # secondary scaling; alpha^2 (D + kappa) must be > 0, D = 12 states (9 without linear_accel)
  process_noise:       # white-noise densities of eq. 4 (per-step variance q^2 dt)
    a_B: 0.2           # (m/s^2)/sqrt(s): how fast a_B (g_B under linear_accel) may change,
                       # >= 0; 1.0 suits the 9-state filter (linear_accel: false)
    w: 0.0             # (rad/s)/sqrt(s): extra random walk on w beyond eq. 4 (0 = paper)
    dw: 1200.0         # (rad/s^2)/sqrt(s): how fast dw may change, >= 0
  initial_std:         # standard deviations around the direct solution (eq. 3) at start
    a_B: 0.5           # m/s^2, > 0
    w: 1.0             # rad/s, > 0
    dw: 5.0            # rad/s^2, > 0
  align: true          # interpolate every sensor to one instant from its delay: and the
                       # offsets the backend measured (the log's delay_ columns); false
                       # takes every value as read at the sample's t (docs/filter.md,
                       # "Sample instants")
  max_gap: 0.5         # s: a longer gap between samples re-initialises the filter, > 0
  sign_std_scale: 1.4  # the published sign confidence is Phi(|w| / (this x sd(w))): 1.4
                       # calibrates it on hand-held motion (1 under model: paper), > 0
  observability_rate: 0.3  # rad/s (17 deg/s): below this |w| states carry the low_rate
                       # flag (w comes mostly from integrating dw), >= 0
  settle_time: 0.2     # s: states this young after (re)initialisation are flagged
                       # "initialising", >= 0
  zero_rate: true      # while the still detector says still (set down, not held), the
                       # pseudo-measurement w = 0, dw = 0; false, or {enabled: true,
                       # std_w: 0.02 (rad/s, > 0), std_dw: 1.0 (rad/s^2, > 0)}: on hand-held
                       # motion set down in its pauses, w there 0.39 deg/s RMS instead of
                       # 1.46 (docs/filter.md, "Still periods")
  offset_tracking: false  # while still, re-estimate the part of the offsets that corrupts
                       # w and dw, a random walk between still periods; or {enabled: true,
                       # walk: 0.001 ((m/s^2)/sqrt(s), > 0)}. Off: its own estimate's jitter
                       # costs more than it gains unless the offsets drift (docs/filter.md)
  still:               # the still detector (on the readings, never on the state), over a
                       # window that restarts when a movement begins:
    window: 0.4        # s, > 0: its exponential weighting; still at the earliest half of
                       # it after the last movement
    var: 2.0           # the readings' variance about a line only gravity's turning may
                       # tilt, over their noise_std^2, averaged over the sensors, below
                       # this (1 when set down; a hand's tremor reads as 2 or more), > 0;
                       # the noise_std of sensors: must be right for the detector to fire
    rate: 0.008        # rad/s: gravity fitted through A's axis columns turns slower, > 0
    g: 0.15            # m/s^2: its norm is within this of 9.80665, > 0
    offset: 0.03       # m/s^2: the window's mean of what is not gravity is within this of
                       # 0 on every sensor (a steady dw or a steady turn about the vertical
                       # shows only there), > 0

# health: sensor checks and the filter's divergence test (src/estimation/sensor_health.hpp).
# A faulty sensor is flagged (STATE flag sensor_fault, STATUS.filter.faulty_sensors); with
# N > 12 it is excluded while the rest keep A of full column rank.
health:
  max_abs: 10000.0     # m/s^2: a reading beyond this is malformed, the sample is refused, > 0
  full_scale: 0.0      # m/s^2: the sensors' range; |y| >= this is clipping (0 = no check)
  clip_samples: 3      # consecutive samples at full scale that mark a sensor faulty, >= 1
  stuck_samples: 50    # identical readings in a row (while others change) = stuck; 0 = off
  recover_samples: 250 # clean samples in a row before a faulty sensor is trusted again
  nis_window: 100      # samples in the NIS test, 0..1024 (0 = off)
  nis_limit: 120.0     # window mean of the NIS (chi^2, 12 dof, mean 12) that is divergence;
                       # the default model's mean is about 6.5 (its dw noise is sized for
                       # flicks, docs/filter.md), so 120 is about 18x the usual mean
  offset_limit: 0.5    # m/s^2: a tracked offset change (filter.offset_tracking) beyond
                       # this marks the sensor faulty, > 0

# backend: where samples come from (gfimud only). Keys depend on the type; the
# hardware types are shown commented out below, with complete examples in
# config/spi-4x-adxl355.yaml, config/i2c-4x-adxl355.yaml and config/can-4-nodes.yaml.
backend:
  type: replay         # replay | spi | i2c | can | candump
  # file (required for replay and candump): a log CSV in the core format
  # ("t,<sensor names>...") or a `candump -l` log. No default; this path is an example.
  file: /var/lib/gfimu/sample.csv
  speed: 1.0           # replay, candump: 1 = the log's own timing, k = k times faster,
                       # 0 = as fast as the estimator takes samples (nothing dropped)
  loop: false          # replay, candump: true = start the file again at its end (t keeps
                       # increasing); false = the backend reports "ended", gfimud stays up
  timeout: 0.5         # s without a sample before STATUS shows the backend "stalled", > 0
  # --- spi / i2c: ADXL355 chips (hal/chips/adxl355.*) ---
  # rate: 1000         # Hz: the chips' ODR (4000 / 2^k, nearest) and, without
  #                    # data_ready, the poll timer; at most 4000
  # range_g: 2         # 2, 4 or 8 (3.9, 7.8, 15.6 ug per LSB)
  # fifo: false        # read FIFO_DATA instead of XDATA3..ZDATA1
  # sync: internal     # internal | external | external_interpolated: the chips' SYNC
  #                    # register (EXT_SYNC 00/01/10), with a common SYNC line at `rate`
  # ext_clk: false     # true = the chips' clock from a common line on INT2 (EXT_CLK,
  #                    # 256 x the ODR); sync: external needs it (docs/hardware.md)
  # recheck: 1.0       # s between read-backs of each chip's register table; a chip
  #                    # that reset is reconfigured and counted (STATUS backend_counters)
  # data_ready: {chip: /dev/gpiochip0, line: 17}   # rising edges, kernel timestamps;
  #                    # absent = poll at `rate`
  # spi: {mode: 0, speed_hz: 5000000, bits: 8}      # spi only
  # nodes:             # one chip each; every sensor mapped exactly once; "-S3" = reversed
  #   - {device: /dev/spidev0.0, axes: {x: S1, y: S2, z: S3}}              # spi
  #     # drdy: {chip: /dev/gpiochip0, line: 27}: the chip's own DRDY, timing its readings
  #   - {device: /dev/i2c-1, address: 0x1d, axes: {x: S4, y: S5, z: S6}}  # i2c (0x1d or 0x53)
  # --- can / candump: CAN nodes, DBC-style frame layouts (hal/can/*) ---
  # interface: can0    # can only: the SocketCAN interface
  # rate: 250          # can only: Hz at which the SYNC frame is sent
  # sync: {id: 0x080}  # can only: send a CANopen-like SYNC (1 counter byte, 1..240);
  #                    # absent = nodes send on their own, epochs by arrival
  # epoch_timeout: 0.02  # s an epoch may stay incomplete before it is dropped
  # nodes:
  #   - id: 0x181      # 11-bit, or 29-bit with extended: true
  #     counter: {start: 48, length: 8}   # the echoed SYNC counter (needed with sync)
  #     signals:       # start bit, length, byte_order little_endian|big_endian, signed,
  #                    # value = raw * scale + offset (m/s^2)
  #       - {sensor: S1, start: 0, length: 16, byte_order: little_endian, signed: true, scale: 0.00980665, offset: 0}

# socket: the Unix stream socket clients (gfimuctl) connect to (gfimud only).
# Under systemd socket activation (gfimud.socket) the socket comes from systemd and
# only max_clients applies here.
socket:
  path: /run/gfimu/gfimu.sock
  mode: "0660"         # octal, quoted
  group: ""            # group owning the socket; "" = gfimud's own group
  max_clients: 128     # 1..4096; further connections get an ERROR and are closed. One
                       # user holds at most 3/4 of them; a connection that sends no request
                       # within 10 s is closed. gfimud raises its soft RLIMIT_NOFILE to
                       # 2 * max_clients + 64 (refusing to start if the hard limit is lower).

# realtime: scheduling of the sample path (gfimud only). Without the privilege
# (RLIMIT_RTPRIO and RLIMIT_MEMLOCK, as the systemd unit sets them, or CAP_SYS_NICE and
# CAP_IPC_LOCK) gfimud logs one warning and runs normally.
realtime:
  priority: 0          # SCHED_FIFO priority P = 1..99 of the estimation thread; the
                       # socket thread runs at P - 1 (at least 1), the shared-memory
                       # notifier at 1. 0 = normal scheduling
  cpu: -1              # pin the sample path (backend, estimation and socket threads) to
                       # this CPU; -1 = any. One CPU for all three keeps each hand-off a
                       # local wake-up: on the 2-vCPU test machine the estimation thread
                       # takes 0.9 % of a core instead of 2.3 (docs/performance.md)
  mlockall: false      # lock all memory (no page faults on the real-time path)

# smoothing: a fixed-lag smoothed state (Rauch-Tung-Striebel, src/estimation/smoother.hpp)
# published in every STATE as "smoothed", beside the zero-lag one: the state of the
# sample `lag` seconds back, using the samples since (docs/filter.md, "Smoothing"). The
# lag is converted to samples from the mean of the first 8 sample intervals (at most
# lag x 4000 samples); nothing is smoothed across a reset. a_B and dw gain within 0.02 s,
# w needs 0.5-1 s. Costs about 3 us per sample whatever the lag.
smoothing:
  lag: 0               # s, 0..1; 0 = off (STATE has no "smoothed")

# recording: raw samples to a log CSV in the core format, with size rotation
# (PATH, PATH.1 ... PATH.max_files), off the real-time thread (gfimud only).
# A write error (full disk) stops the recording, shown in STATUS; estimation goes on.
# The offsets a backend measured go into delay_<sensor> columns, from the first sample
# with a non-zero one (a new file if rows were written before), so gfimu-replay of the
# recording gives the daemon's states.
recording:
  # path: /var/lib/gfimu/record.csv   # default: absent = no recording
  max_bytes: 67108864  # rotate before a file exceeds this many bytes (>= 4096; 64 MiB)
  max_files: 8         # rotated files kept, 1..1000

# mqtt: the MQTT bridge gfimu-mqtt (package gfimu-mqtt, gfimu-mqtt.service), which reads
# this gfimud's socket and publishes to a broker (docs/fleet.md). gfimud checks and
# ignores this section; it opens no network socket itself. Topics: PREFIX/UNIT/state (each
# STATE), PREFIX/UNIT/imu (sensor_msgs/Imu-shaped JSON), PREFIX/UNIT/status (STATUS every
# 5 s, retained; "offline" when the bridge stops, dies or has no gfimud).
mqtt:
  host: localhost      # the broker
  # port: 1883         # default 1883, or 8883 with tls
  # unit: rig-7        # one topic level (no '/', '+', '#'); default: the host name
  topic_prefix: gfimu  # one or more topic levels, e.g. site1/gfimu
  rate: 10             # Hz of published states, decimated by gfimud on the samples'
                       # clock (WATCH rate); 0 = every state
  qos: 0               # 0..2
  keepalive: 60        # s, 5..65535; the broker publishes the last will after 1.5 x this
                       # without a word from a bridge whose connection did not close
  # tls:               # TLS to the broker: ca checks its certificate (and host name);
  #   ca: /etc/gfimu/mqtt-ca.pem       # cert and key, together, authenticate the bridge
  #   cert: /etc/gfimu/mqtt-client.pem
  #   key: /etc/gfimu/mqtt-client.key
  # username: rig-7
  # password_file: /etc/gfimu/mqtt.password  # its first line; not readable by others
  #                                          # (chgrp gfimu; chmod 0640)
