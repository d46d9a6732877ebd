"""Which of the loop's shared modules run compiled (mypyc) and which from their source.

``setup.py`` compiles the modules every tick runs (``MODULES``: the model's scalar
kernels, the device base, the cores, the protocol, the delay line, the simulated device
and operator; and the model's loops over a trace's rows, for the metrics) with mypyc
where mypyc is installed,
which ``make`` sees to.  mypyc compiles the very source the daemons and the virtual runner
import, type annotations included: there is no second implementation to keep in step,
and the same code runs in Python where nothing was built.  The build writes
``common/model/_compiled.json``: each module's SHA-256 at build time.

Python imports an extension module in preference to the source beside it, so a compiled
module that no longer matches its source would silently run old code.  ``install()``, run
by ``common.model`` (which ``common.core`` and ``common.hal`` import first) before any
module of the group is imported, hashes the sources (well under a millisecond) and, if any
changed since the build, imports every module of the group from its source: the compiled
modules call each other natively, so it is all or none.  ``stale_warning()`` is the line
the daemons and ``teleop-experiment`` then log.  ``TELEOP_PURE_PYTHON=1`` runs the source on
purpose (tests compare the two).
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent  # where the package ``common`` is
MANIFEST = HERE / "_compiled.json"
MODULES = ("common.model.dynamics", "common.model.rows", "common.hal.device", "common.core.control", "common.core.cores", "common.core.coupling", "common.core.delay",
           "common.core.estimation", "common.core.events", "common.core.lockstep", "common.core.messages", "common.core.native_scheme", "common.core.protocol", "common.core.ratelog", "common.core.safety",
           "common.core.schemes", "common.core.side", "common.core.wire", "common.hal.sim.environment",
           "common.hal.sim.motion", "common.hal.sim.operator", "common.hal.sim.plant")
"""The group mypyc compiles (setup.py reads it from here)."""


LIBRARY = "common._loop"
"""The one shared library mypyc builds for the whole group (``common/_loop__mypyc.*.so``),
beside a small shim extension per module.  One library, not one per module: with 22
libraries the loop ran 10 % slower (its calls between modules through each library's
table of exported functions, its working set spread over 22 copies of the runtime and
data; callgrind: +18 % first-level cache misses), which one library of one C file per
module (mypyc's ``multi_file``), each compiled only when it changed, keeps without the
cost in build time (docs/performance.md, session 13)."""


STATE: dict = {"mode": "source", "reason": "not built with mypyc"}
"""``mode``: ``compiled`` or ``source``; ``reason``: why source, for summaries and logs."""


def source_path(module: str) -> Path:
    return ROOT.joinpath(*module.split(".")).with_suffix(".py")


def digest(module: str) -> str:
    return hashlib.sha256(source_path(module).read_bytes()).hexdigest()


class _SourceFirst:
    """Finds the group's modules as their .py files, ahead of the extension modules beside them.

    (A meta path finder is any object with ``find_spec``: importlib.abc's base class, which
    brings importlib.resources with it, cost every command some 10 ms of start-up.)"""

    def find_spec(self, fullname, path=None, target=None):
        if fullname in MODULES:
            return importlib.util.spec_from_file_location(fullname, source_path(fullname))
        return None


def _built() -> dict[str, str] | None:
    try:
        return json.loads(MANIFEST.read_text())["modules"]
    except (OSError, ValueError, KeyError):
        return None


def _extension_exists(stem: Path) -> bool:
    return any(stem.with_name(stem.name + suffix).exists() for suffix in importlib.machinery.EXTENSION_SUFFIXES)


def _extension_beside(module: str) -> bool:
    return _extension_exists(source_path(module).with_suffix(""))


def _library_built() -> bool:
    lib = ROOT.joinpath(*LIBRARY.split("."))
    return _extension_exists(lib.with_name(lib.name + "__mypyc"))


def install() -> None:
    if STATE.get("installed"):
        return
    STATE["installed"] = True
    built = _built()
    if built is None and not any(_extension_beside(m) for m in MODULES):
        return  # nothing compiled: Python imports the sources anyway
    if os.environ.get("TELEOP_PURE_PYTHON"):
        reason = "TELEOP_PURE_PYTHON is set"
    else:
        if built is None:
            reason = "compiled files with no record of their sources"
        elif not (_library_built() and all(_extension_beside(m) for m in MODULES)):
            reason = "the build is incomplete (an extension of the group did not compile)"
        else:
            changed = [m for m in MODULES if built.get(m) != digest(m)]
            if not changed:
                STATE.update(mode="compiled", reason="")
                return
            reason = "changed since the build: " + ", ".join(str(source_path(m).relative_to(ROOT)) for m in changed)
        STATE["stale"] = True
    STATE.update(mode="source", reason=reason)
    sys.meta_path.insert(0, _SourceFirst())


def stale_warning() -> str | None:
    """The line the commands log (a WARNING) when the build is stale, else None.  Not printed
    at import: a command's output stays its own, and its log says it once."""
    if not STATE.get("stale"):
        return None
    return (f"the compiled loop modules are stale ({STATE['reason']}): running them from their source, "
            "slower; `make` (or pip install -e .) compiles them again")


def status() -> str:
    """``compiled (mypyc)`` or ``source (<why>)``: for summaries and logs."""
    return "compiled (mypyc)" if STATE["mode"] == "compiled" else f"source ({STATE['reason']})"
