# A stability map: the stiff wall against delay and stiffness, for each scheme.
#   .venv/bin/teleop-sweep --grid config/sweeps/wall_stability.yaml --out out/sweep_wall
# 24 points of 12 s (the wall's three contacts); heatmaps per scheme of energy generated,
# peak environment torque, gap after contact and transparency (docs/sweep.md).
base: config/scenarios/wall.yaml
duration_s: 12
grid:
  scheme: [paper, tdpa, wave]
  delay_ms: [0, 100, 250, 500]
  obstacles.0.stiffness: [500, 2000]
