"""The switch between the compiled kernels and their Python references.

``common.model._plant`` (the simulator's physics step and hand), ``common.model._wire``
(the datagram decoder and encoder of ``common.core.wire``) and ``common.model._tracefmt`` (trace rows
as CSV text, for ``common.experiments.trace``; these two live here only because this is
where the compiled kernels are switched) are optional C extensions built at install
where a compiler is available; their results are those of the Python code, which stays
the reference (tests hold them equal bit for bit).  ``TELEOP_PURE_PYTHON=1`` in the
environment disables them all, at import time.  Everything that can use a kernel asks here.
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

PURE_PYTHON = bool(os.environ.get("TELEOP_PURE_PYTHON"))


def _load(name: str) -> ModuleType | None:
    if PURE_PYTHON:
        return None
    try:
        return importlib.import_module(f"common.model.{name}")
    except ImportError:  # pragma: no cover - installed without a C compiler
        return None


plant: ModuleType | None = _load("_plant")
"""integrate, hand_torque, LAYOUT; None when not built or disabled."""
wire: ModuleType | None = _load("_wire")
"""decode, decode_sealed, encode (the datagram codec of common.core.wire), configured at that
module's import with the layout of common.core.datagram; None when not built or disabled."""
tracefmt: ModuleType | None = _load("_tracefmt")
"""format_rows (trace rows as CSV text, the bytes of np.savetxt); None when not built or disabled."""


def status() -> dict[str, str]:
    """Which arithmetic runs, for summaries and logs."""
    return {"plant": "compiled" if plant is not None else "python",
            "wire": "compiled" if wire is not None else "python",
            "tracefmt": "compiled" if tracefmt is not None else "python"}
