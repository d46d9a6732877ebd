# Slave side: the remote Phantom Omni.  Units: SI unless the key says otherwise.
rate_hz: 1600                 # control loop rate, Hz (the paper's 1600)

control:
  kp: [400, 400, 400]         # Kp of eq 24, 1/s^2 (positive)
  kd: [40, 40, 40]            # Kd of eq 24, 1/s (positive)
  hold_damping: [0.01, 0.01, 0.005]  # N*m*s/rad, damping of the hold state before the first master state
  scheme: paper               # paper (eqs 24-25) | tdpa | wave; both sides must agree (docs/schemes.md)
  tdpa:                       # time-domain passivity: observers, passivity controllers, drift compensation
    passivity_control: true   # false: the observers only watch
    drift_compensation: true  # the slave's reference walks back to the master's position with spare energy
    drift_gain: 2.0           # 1/s
    drift_max_speed: 0.5      # rad/s
  wave:                       # wave variables (Niemeyer & Slotine 2004)
    impedance: [0.1, 0.1, 0.05]   # b per joint, N*m*s/rad (the same on both sides)
    filter_hz: 15             # low-pass of the incoming waves
    drift_correction: true    # correct the slave toward the master's position, never adding wave energy
    drift_gain: 2.0           # 1/s

estimator:
  bandwidth_hz: 20            # tracking-filter bandwidth for q', q'' (docs/control.md)

model:                        # the controller's model (the hats)
  constants: paper            # paper | public_copy (k8 = 164.458e-3)
  coriolis: christoffel       # christoffel (consistent with M) | printed (eq 6 as printed)

device:
  backend: simulated          # simulated | openhaptics
  simulated:
    substeps: 2               # physics steps per control tick
    encoder_quantum: 4.0e-4   # rad per encoder count
    torque_limit: [0.35, 0.35, 0.35]   # N*m
  openhaptics:                # docs/openhaptics.md
    library: null             # path to libHD.so; null: $TELEOP_LIBHD, then the system search path
    device_name: null         # HD device name; null: HD_DEFAULT_DEVICE ("Default Device", "Default PHANToM": named ones)
    torque_limit: [0.35, 0.35, 0.35]   # N*m, per joint, in the model's joints
    joint_map:                # libHD's joint angles -> the model's: q = sign * a + offset
      sign: [1, 1, 1]
      offset_deg: [0, 0, 0]
      elbow: absolute         # absolute (libHD reports the elbow from the vertical, as the model) | relative
    watchdog_ms: 20           # the C servo callback ramps the torque to zero when not refreshed this long
    ramp_ms: 20               # ... over this long
    recover_ms: 100           # after a device error (warm motors, max velocity) the torque restarts from zero over this
    calibration_timeout_s: 30 # wait this long for calibration (stylus in the inkwell), then exit 2
    servo_rt_priority: 60     # SCHED_FIFO for libHD's servo thread if it runs at ordinary priority (0: leave it)

network:
  listen: 127.0.0.1:47002     # HOST:PORT this daemon binds
  peer: 127.0.0.1:47001       # HOST:PORT of the master
  delay_ms: 0                 # injected delay on what this side sends, ms (paper: 0 and 500)
  jitter_ms: 0                # extra uniform 0..J ms per datagram
  loss: 0                     # probability of dropping a datagram this side sends
  seed: 0                     # seed of the jitter and loss draws
  link_timeout_ms: 25         # watchdog: link down after this long without a valid datagram (40 ticks)
  hello_interval_ms: 100      # HELLO period while the link is not up
  timer: timerfd              # timerfd (kernel periodic timer) | sleep (asyncio.sleep, ms resolution)
  pm_qos: true                # hold /dev/cpu_dma_latency at 0 while running (root): CPUs stay out of deep idle
  rt_priority: 50             # SCHED_FIFO priority of the loop where allowed (root/CAP_SYS_NICE); 0: ordinary
  tick_phase: 0.5             # ticks at (k + phase) periods of CLOCK_MONOTONIC: master 0.0, slave 0.5 (never together)
  # key_file: /etc/teleop/key.hex   # pre-shared key (hex, chmod 600); required off loopback unless insecure
  # insecure: false           # allow a non-loopback listen address without a key
  # max_age_ms: 550           # drop data older than this; default: delay_ms + jitter_ms + 50; 0: off
