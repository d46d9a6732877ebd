"""What a simulated Phantom Omni is made of: device profiles (``device.profile`` in a scenario).

A profile gives the plants' friction and gravity, the parts of a real arm that the paper's
model (eqs 5-7, Nygaard's constants) leaves out or may have wrong; the controllers keep the
paper's model whatever the profile, so the profile's difference is model error they meet.

* ``simulated`` (the default): the paper's constants, light friction (2e-4 N*m*s/rad,
  3e-3 N*m): the simulated Omni of the earlier versions.
* ``identified``: the friction and gravity identified on two Touch/Omni arms in the public
  repository 0xemkey/4ChannelBiLateralTeleop, commit 9362f4fb29345d756efb8ce53eef1e1171afc3eb:
  ``dob_logs/results/inertia_left.json`` and ``inertia_right.json`` (per joint,
  tau - g(q) = M_n q'' + b q' + c sgn q', fitted on about 120 000 samples with Savitzky-Golay
  derivatives, tau = J^T F in SI), and ``dob_logs/results/gravity_left_minimal.json``
  (gravity at 10 rest poses).  The master is the left arm, the slave the right one (a
  choice: the source does not say which it teleoperated from).  Values used:

  ===========  =========================  ==========================
  joint        left b / c                 right b / c
               (N*m*s/rad / N*m)          (N*m*s/rad / N*m)
  ===========  =========================  ==========================
  waist        0.0637 / 0.0161 (R² 0.85)  0.0677 / 0.0129 (R² 0.78)
  shoulder     0.0181 / 0.0172 (R² 0.36)  0.0142 / 0.0244 (R² 0.53)
  elbow        0.0119 / 0.0189 (R² 0.37)  0.0369 / 0.0144 (R² 0.49)
  ===========  =========================  ==========================

  Gravity: eq 7's form (k8 cos q2 + k10 (q2 - pi/2), k9 sin q3) fitted here by least squares
  to the 10 poses' measured torques of gravity_left_minimal.json ("g_nm" of its per-pose
  table): k8 = 0.0963, k10 = 0.0177, k9 = 0.0800 N*m (rms residual 4.4 and 3.4 mN*m; the
  paper's constants miss the same poses by 47 and 13 mN*m rms: the measured shoulder carries
  0.05-0.07 N*m where the paper's model gives 0.01-0.02).  Both arms get the left arm's map
  (the right arm's was not published).

  Inertia stays the paper's: the source's M_n is one constant per joint (3.37e-3, 2.95e-3,
  2.33e-4 kg*m^2 on the left arm) where the model's M depends on the pose and couples the
  shoulder and elbow; the waist and shoulder agree with the model's m11 and m22 at the
  workspace's centre within 3 and 17 %, the elbow's is 3-5 times below k7 = 6.52e-4 and cannot
  replace it without M losing positive definiteness (m23 reaches 1.1e-3 kg*m^2).

  The source's own caveats: not peer reviewed; the excitation was Cartesian, so the per-joint
  values are biased; M_n a constant per joint; the shoulder and elbow fits explain a third to
  a half of the variance (R² above).

Vendor figures for the Omni (CHAI3D, src/devices/CPhantomDevices.cpp, chai3d/chai3d commit
4eb9c3cb253b43e3b73ba8a9096d4b8c77742a13): 3.3 N peak force, 700 N/m and 5 N*s/m the most it
renders, 0.10 m workspace radius: limits of rendering, not friction; none of them enters a profile.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

Vec3 = tuple[float, float, float]

SOURCE_4CH: Final = ("0xemkey/4ChannelBiLateralTeleop@9362f4fb29345d756efb8ce53eef1e1171afc3eb: "
                     "dob_logs/results/inertia_left.json, inertia_right.json, gravity_left_minimal.json")


@dataclass(frozen=True)
class DeviceProfile:
    """The plants' friction per role and, where identified, their gravity constants."""

    name: str
    master_viscous: Vec3       # N*m*s/rad
    master_coulomb: Vec3       # N*m
    slave_viscous: Vec3
    slave_coulomb: Vec3
    gravity: Vec3 | None       # the plants' (k8, k9, k10), N*m; None: the controllers' own
    source: str


PROFILES: Final = {
    "simulated": DeviceProfile("simulated", (2e-4, 2e-4, 2e-4), (3e-3, 3e-3, 3e-3), (2e-4, 2e-4, 2e-4),
                               (3e-3, 3e-3, 3e-3), None, "the paper's model with light friction (a choice)"),
    "identified": DeviceProfile(
        "identified",
        master_viscous=(0.06367, 0.01806, 0.01186),   # inertia_left.json, b_visc
        master_coulomb=(0.01606, 0.01719, 0.01890),   # inertia_left.json, c_coulomb_nm
        slave_viscous=(0.06767, 0.01423, 0.03691),    # inertia_right.json, b_visc
        slave_coulomb=(0.01294, 0.02436, 0.01443),    # inertia_right.json, c_coulomb_nm
        gravity=(0.09628, 0.07998, 0.01766),          # fitted to gravity_left_minimal.json's poses
        source=SOURCE_4CH),
}
DEFAULT_PROFILE: Final = "simulated"
