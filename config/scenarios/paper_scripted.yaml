# The experiment of Section 5: 45 s in which the slave meets obstacles on joints 1, 2 and 3.
# Obstacles are fixed in space, like the paper's sponge: contact times follow from where the
# operator's motion takes the slave (with a 500 ms delay the slave gets there half a second later).
#   joint 1: the side sponge, touched perpendicular at about 9-12 s, then pressed and slid
#            along (parallel) from about 18 s to 30 s
#   joint 2: a shelf above the upper arm, hit at about 14-15, 17-18 and 27-30 s
#   joint 3: a stop in front of the lower arm, hit at about 25-30 s
name: paper_scripted
# paper.yaml with the scripted operator: it follows its waypoints whatever it feels, so the
# contact durations are the script's at every delay (the first version's reproduction)
duration_s: 45
delay_ms: 0
startup_s: 1.0

operator:
  # [t_s, q1_deg, q2_deg, q3_deg]
  waypoints_deg:
    - [0.0,    0, 30, 20]
    - [1.5,    0, 30, 20]
    - [4.0,  -15, 38, 28]
    - [6.5,   -5, 25, 12]
    - [9.0,   17, 30, 20]     # into the side sponge (perpendicular)
    - [11.0,  17, 30, 20]
    - [12.2,  -8, 32, 22]     # away from it
    - [13.3,  -5, 38, 36]
    - [14.2,  -5, 66, 54]     # upper arm up against the shelf
    - [14.9,  -5, 66, 54]
    - [15.8,  -5, 38, 36]
    - [16.4,  -5, 38, 36]
    - [17.2,  -5, 66, 54]     # and again
    - [17.8,  -5, 66, 54]
    - [18.6,  -5, 38, 36]
    - [19.6,  17, 38, 36]     # back into the side sponge
    - [22.0,  17, 44, 44]     # sliding along it (parallel)
    - [24.0,  17, 42, 42]
    - [25.2,  17, 44, 84]     # lower arm forward against the stop
    - [26.4,  17, 44, 84]
    - [27.3,  17, 66, 84]     # upper arm against the shelf as well
    - [29.5,  17, 66, 84]
    - [30.8,  -5, 32, 22]     # away from everything
    - [33.0, -10, 28, 16]
    - [36.0,   0, 38, 30]
    - [39.0, -12, 25, 15]
    - [42.0,   0, 30, 20]
  sines:
    - {joint: 1, amplitude_deg: 2, period_s: 3.0, start_s: 2.0}
    - {joint: 2, amplitude_deg: 2, period_s: 2.5, start_s: 2.0}
    - {joint: 3, amplitude_deg: 2, period_s: 2.0, start_s: 2.0}
  hand:
    stiffness: [4.0, 4.0, 4.0]      # N*m/rad
    damping: [0.06, 0.06, 0.04]     # N*m*s/rad
    gravity_support: 1.0

obstacles:
  - type: sponge                    # the side sponge (joint 1): a vertical face through the waist axis
    point: [0.0, 0.0, -0.135]       # m, base frame of the tip (x right, y up, z to the user)
    normal: [0.990268, 0.0, 0.139173]   # out of the sponge: touched once q1 passes 8 degrees
    stiffness: 120.0                # N/m
    damping: 4.0                    # N*s/m
    friction: 1.0                   # N*s/m, drag when sliding along it
  - type: joint_wall                # the shelf (joint 2)
    joint: 2
    side: upper
    position_deg: 50
    stiffness: 4.0                  # N*m/rad
    damping: 0.02                   # N*m*s/rad
  - type: joint_wall                # the stop in front of the lower arm (joint 3)
    joint: 3
    side: upper
    position_deg: 70
    stiffness: 2.0
    damping: 0.01

model_error:
  k_scale: [1.08, 0.93, 1.1, 0.95, 1.15, 1.06, 0.92, 1.05, 0.95, 1.04]
  viscous: [3.0e-4, 3.0e-4, 2.0e-4]
  coulomb: [4.0e-3, 4.0e-3, 3.0e-3]
