# A long push on the stiff wall for the scheme tests: the scripted hand moves joint 1 into
# the wall's face (8 degrees) and keeps pushing toward 14 degrees from 2 s to the end, so a
# contact lasts many round trips (the quasi-static regime where wave variables make the
# channel a spring of stiffness b/T).
name: wall_hold
duration_s: 10
startup_s: 1.0
operator:
  model: scripted
  waypoints_deg:
    - [0.0,  0, 30, 20]
    - [1.0,  0, 30, 20]
    - [2.0, 14, 30, 20]
    - [10.0, 14, 30, 20]
  hand:
    stiffness: [4.0, 4.0, 4.0]
    damping: [0.06, 0.06, 0.04]
    gravity_support: 1.0
obstacles:
  - type: sponge
    point: [0.0, 0.0, -0.135]
    normal: [0.990268, 0.0, 0.139173]
    stiffness: 2000.0
    damping: 2.0
    friction: 0.0
