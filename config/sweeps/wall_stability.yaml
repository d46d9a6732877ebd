# A stability map: the stiff wall against delay and stiffness, for each scheme.
#   .venv/bin/teleop-sweep --grid config/sweeps/wall_stability.yaml --out out/sweep_wall
# 24 points of the whole scenario, 20 s: the wall's three contacts, then at least 3 s at rest,
# so that the gap after contact is measured; heatmaps per scheme of energy generated, peak
# environment torque, gap after contact and transparency, one colour scale per metric (docs/sweep.md).
base: config/scenarios/wall.yaml
grid:
  scheme: [paper, tdpa, wave]
  delay_ms: [0, 100, 250, 500]
  obstacles.0.stiffness: [500, 2000]
