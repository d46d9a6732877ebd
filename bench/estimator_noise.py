"""Velocity/acceleration noise from quantized encoder angles at 1600 Hz: finite differences vs the filter.

Prints JSON: rms error of q' and q'' against the exact derivatives of a 0.5 Hz,
0.3 rad sine sampled through a 4e-4 rad encoder, and the torque noise it would put
into M q'' (M ~ 3.4e-3 kg m^2, joint 1 at a typical pose).
"""

import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from common.core.estimation import FiniteDifference, JointStateEstimator  # noqa: E402

DT, QUANTUM, M11 = 1 / 1600, 4.0e-4, 3.4e-3


def measure(est, seconds=10.0):
    w = 2 * math.pi * 0.5
    ev, ea = [], []
    n = int(seconds / DT)
    for i in range(1, n):
        t = i * DT
        q = 0.3 * math.sin(w * t)
        qq = round(q / QUANTUM) * QUANTUM
        _, v, a = est.update((qq, qq, qq), t)
        if t > 2.0:
            ev.append(v[0] - 0.3 * w * math.cos(w * t))
            ea.append(a[0] + 0.3 * w * w * math.sin(w * t))
    rms = lambda x: math.sqrt(sum(e * e for e in x) / len(x))
    return {"vel_rms_rad_s": round(rms(ev), 5), "acc_rms_rad_s2": round(rms(ea), 3),
            "M_acc_rms_mNm": round(M11 * rms(ea) * 1000, 3)}


def main():
    out = {"finite_difference": measure(FiniteDifference())}
    for bw in (10, 20, 30, 40, 50, 80):
        out[f"tracking_filter_{bw}Hz"] = measure(JointStateEstimator(bw))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
