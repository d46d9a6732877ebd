"""The energy that the controllers and the channel put into the two devices, audited from
a merged trace alone (docs/schemes.md, "Audit"): what a reader with only ``trace.csv``
can check, independent of the schemes' own observers.

Over tick k the device applies tau_k (a zero-order hold: the torque written at t_k acts
until t_{k+1}) while its true angle moves from q_k to q_{k+1}, so the work done on it is
exactly tau_k . (q_{k+1} - q_k).  Of tau_k, N(q_k) only carries the links' weight (its
work is the change of a potential, stored, not generated); the rest is what the scheme
applies.  The energy put in up to tick n is

    E(n) = sum_{k<n} sum_{device, joint} (tau_k - N(q_k)) . (q_{k+1} - q_k)

and a passive controller-and-channel keeps E(n) <= 0 at every n (it can only return
energy it received, from the hand or from the slave's environment).  ``energy_in_max_j``
is max_n E(n).  ``chatter_ticks`` counts the ticks at which the master's torque changes
by more than ``jump_nm`` on some joint (a limit cycle of a passivity controller shows
there first: the operator feels it).
"""

from __future__ import annotations

import numpy as np

from ..model.rows import gravity3_array
from .trace import joint_cols

JUMP_NM = 0.1  # N*m: a step a hand feels as a tap
LIMIT_J = 2.0e-3      # the most the controllers and the channel may put into the devices (issue 27)
MAX_CHATTER = 20      # ticks with a master torque jump over JUMP_NM, at most


def _cols(trace: np.ndarray, prefix: str) -> np.ndarray:
    return trace[:, joint_cols(prefix)]


def device_energy(trace: np.ndarray, k, jump_nm: float = JUMP_NM) -> dict:
    """The audit of a merged trace (``TRACE_COLUMNS``), ``k`` the model's parameters whose
    N(q) is taken out (``SideConfig.model.build().params.k``).  Returns the worst energy put
    into both devices (J; ``energy_in_max_j``), the same per device, the final value, and
    the master's torque jumps (``chatter_ticks``)."""
    qm, qs = _cols(trace, "q_m"), _cols(trace, "q_s")
    tau_h, tau_s = _cols(trace, "tau_h"), _cols(trace, "tau_s")
    if len(trace) < 2:
        return {"energy_in_max_j": 0.0, "master_in_max_j": 0.0, "slave_in_max_j": 0.0,
                "energy_final_j": 0.0, "chatter_ticks": 0}
    pm = ((tau_h[:-1] - gravity3_array(tuple(k), qm[:-1])) * np.diff(qm, axis=0)).sum(axis=1)
    ps = ((tau_s[:-1] - gravity3_array(tuple(k), qs[:-1])) * np.diff(qs, axis=0)).sum(axis=1)
    em, es = np.cumsum(pm), np.cumsum(ps)
    total = em + es
    jumps = (np.abs(np.diff(tau_h, axis=0)) > jump_nm).any(axis=1)
    return {"energy_in_max_j": float(max(0.0, total.max())),
            "master_in_max_j": float(max(0.0, em.max())), "slave_in_max_j": float(max(0.0, es.max())),
            "energy_final_j": float(total[-1]), "chatter_ticks": int(jumps.sum())}

