# free.yaml's motion on plants with the friction and gravity identified on two real Touch/Omni
# arms (device.profile: identified; common/hal/sim/profiles.py has the values and their source:
# 0xemkey/4ChannelBiLateralTeleop, commit 9362f4fb29345d756efb8ce53eef1e1171afc3eb,
# dob_logs/results/inertia_left.json, inertia_right.json, gravity_left_minimal.json).
# The controllers keep the paper's model: what the identified arm differs by is model error.
name: free_identified
duration_s: 40
delay_ms: 0                   # each way; --delay-ms overrides
startup_s: 1.0                # settling time excluded from the statistics

operator:
  # [t_s, q1_deg, q2_deg, q3_deg], joined by minimum-jerk segments
  waypoints_deg:
    - [0.0,   0, 30, 20]
    - [1.5,   0, 30, 20]
    - [5.0,  25, 45, 40]
    - [9.0, -25, 20, 10]
    - [13.0, 15, 60, 55]
    - [17.0, -10, 35, 0]
    - [21.0, 30, 50, 60]
    - [25.0, -30, 25, 30]
    - [29.0, 0, 70, 45]
    - [33.0, 20, 30, 10]
    - [37.0, 0, 30, 20]
  sines:
    - {joint: 1, amplitude_deg: 6, period_s: 3.0, start_s: 2.0}
    - {joint: 2, amplitude_deg: 5, period_s: 2.5, start_s: 2.0}
    - {joint: 3, amplitude_deg: 6, period_s: 2.0, start_s: 2.0}
  hand:
    stiffness: [4.0, 4.0, 4.0]      # N*m/rad
    damping: [0.06, 0.06, 0.04]     # N*m*s/rad
    gravity_support: 1.0

device:
  profile: identified         # (default: simulated, the paper's constants with light friction)
