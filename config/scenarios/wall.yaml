# A stiff wall: the slave's joint 1 hits a rigid face (2000 N/m, about 17 times the paper
# scenario's sponge) three times, then the operator rests away from it to the end (20 s; at least 3 s at rest at both delays).  What the
# paper's scheme does against it (contact force, chatter, limit cycles, penetration) is in
# docs/wall.md; the energy of the contacts is what the delay-robust schemes are about.
name: wall
duration_s: 20
delay_ms: 0
startup_s: 1.0

operator:
  model: reactive
  # [t_s, q1_deg, q2_deg, q3_deg]
  waypoints_deg:
    - [0.0,   0, 30, 20]
    - [1.0,   0, 30, 20]
    - [2.5,  14, 30, 20]      # into the wall (its face is at q1 = 8 degrees)
    - [3.5,  14, 30, 20]
    - [4.5,   0, 30, 20]      # away
    - [6.0,  14, 30, 20]      # again
    - [7.0,  14, 30, 20]
    - [8.0,   0, 30, 20]
    - [9.5,  14, 30, 20]      # and a third time
    - [10.5, 14, 30, 20]
    - [11.5,  0, 30, 20]      # then at rest, away from it, to the end
  hand:
    stiffness: [4.0, 4.0, 4.0]
    damping: [0.06, 0.06, 0.04]
    gravity_support: 1.0

obstacles:
  - type: sponge                    # a rigid face, vertical, through the waist axis
    point: [0.0, 0.0, -0.135]
    normal: [0.990268, 0.0, 0.139173]
    stiffness: 2000.0               # N/m
    damping: 2.0                    # N*s/m
    friction: 0.0
