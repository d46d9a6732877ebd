"""The model's scalar functions at every row of a trace, each in one compiled loop: the
run's metrics (``common.experiments.metrics``) evaluate N(q) and the stylus tip at tens of
thousands of rows, where a Python call per row took most of their time.  The functions are
``dynamics``' own (one definition): the values are theirs, bit for bit.
"""

from __future__ import annotations

from .dynamics import gravity3, tip_position


def gravity3_rows(k: tuple[float, ...], q2: list[float], q3: list[float]) -> list[float]:
    """``gravity3`` at each (q2[i], q3[i]), the rows' three values one after another."""
    out: list[float] = []
    for i in range(len(q2)):
        g = gravity3(k, q2[i], q3[i])
        out.append(g[0])
        out.append(g[1])
        out.append(g[2])
    return out


def tip_positions(q1: list[float], q2: list[float], q3: list[float]) -> list[float]:
    """``tip_position`` at each row, its three values one after another."""
    out: list[float] = []
    for i in range(len(q1)):
        p = tip_position(q1[i], q2[i], q3[i])
        out.append(p[0])
        out.append(p[1])
        out.append(p[2])
    return out
