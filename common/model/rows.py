"""The model's functions at every row of a trace: the run's metrics and energy audit
(``common.experiments``) evaluate N(q) and the stylus tip at tens of thousands of rows,
where a Python call per row took most of their time.  ``tip_positions`` is a compiled loop
of ``dynamics``' own function (its values bit for bit); ``gravity3_array`` is eq 7 over
numpy columns, held to ``gravity3`` by a test.
"""

from __future__ import annotations

from typing import Any

from .dynamics import HALF_PI, tip_position


def gravity3_array(k: tuple[float, ...], q: Any) -> Any:
    """``gravity3`` at every row of ``q`` (a numpy array of shape (n, 3)), as an (n, 3) array:
    eq 7 written once more, over whole columns.  The audit and the metrics take N(q) at every
    row of a trace (72 000 for paper.yaml), where a compiled loop of ``gravity3`` spent 25 ms
    per call, most of it boxing the rows into lists and back; ``tests/test_rows.py`` holds
    the two to the same values, row by row."""
    import numpy as np

    q = np.asarray(q, dtype=float)
    g = np.zeros((len(q), 3))
    g[:, 1] = k[7] * np.cos(q[:, 1]) + k[9] * (q[:, 1] - HALF_PI)
    g[:, 2] = k[8] * np.sin(q[:, 2])
    return g


def tip_positions(q1: list[float], q2: list[float], q3: list[float]) -> list[float]:
    """``tip_position`` at each row, its three values one after another."""
    out: list[float] = []
    for i in range(len(q1)):
        p = tip_position(q1[i], q2[i], q3[i])
        out.append(p[0])
        out.append(p[1])
        out.append(p[2])
    return out
