# The compiled kernels are optional: without a C compiler the package still installs and
# the same code runs in Python.  common/model/_plant.c is the simulator's physics step,
# common/model/_wire.c the datagram decoder and encoder,
# common/model/_tracefmt.c the trace's CSV formatting (the bytes of np.savetxt),
# common/model/_control.c the control core's computed torque and tracking filter (these two take
# the model's formulas from common/model/omni.h), and tests hold each equal to its Python
# reference; common/hal/_hdservo.c is the OpenHaptics servo callback.  -ffp-contract=off: no fused multiply-add where Python rounds twice.
#
# The modules every tick runs (common.model.compiled.MODULES) are compiled with mypyc, a
# build requirement (pyproject.toml): the same source, made a C extension, about twice as
# fast in the daemons' loop and the virtual runner alike.  Where mypyc is missing they stay
# Python.  The build records each source's hash in common/model/_compiled.json, so that a
# source edited after the build runs from its source, never as the stale compiled code.
import hashlib
import importlib.util
import json
import os
from pathlib import Path

from setuptools import Extension, setup

FLAGS = ["-O2", "-ffp-contract=off"]
HEADERS = ["common/model/omni.h"]

HERE = Path(__file__).resolve().parent
MANIFEST = HERE / "common" / "model" / "_compiled.json"


def group_module():
    """common/model/compiled.py (the group and its library's name), read without importing the package."""
    spec = importlib.util.spec_from_file_location("_teleop_compiled", HERE / "common" / "model" / "compiled.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def mypyc_extensions() -> list[Extension]:
    try:
        from mypyc.build import mypycify
    except ImportError:
        MANIFEST.unlink(missing_ok=True)  # nothing compiled now: no record that says otherwise
        return []
    group = group_module()
    modules = group.MODULES
    paths = [os.path.join(*m.split(".")) + ".py" for m in modules]
    exts = mypycify(["--ignore-missing-imports", "--follow-imports=silent"] + paths, opt_level="3",
                    group_name=group.GROUP_LIBRARY)
    for ext in exts:
        # the generated C compares a float with itself to test for NaN; no fused multiply-add,
        # as in the kernels (bit-for-bit the arithmetic of the interpreted source)
        ext.extra_compile_args = list(ext.extra_compile_args or []) + ["-ffp-contract=off",
                                                                       "-Wno-error=tautological-compare"]
        ext.optional = True  # without a C compiler the package installs and runs the source
    MANIFEST.write_text(json.dumps({"compiler": "mypyc", "modules": {
        m: hashlib.sha256((HERE / p).read_bytes()).hexdigest() for m, p in zip(modules, paths)}}, indent=1) + "\n")
    return exts


setup(ext_modules=mypyc_extensions() + [
    Extension("common.model._plant", sources=["common/model/_plant.c"], depends=HEADERS,
              include_dirs=["common/model"], optional=True, extra_compile_args=FLAGS),
    Extension("common.model._control", sources=["common/model/_control.c"], depends=HEADERS,
              include_dirs=["common/model"], optional=True, extra_compile_args=FLAGS),
    Extension("common.model._wire", sources=["common/model/_wire.c"], optional=True, extra_compile_args=FLAGS),
    Extension("common.model._tracefmt", sources=["common/model/_tracefmt.c"], optional=True, extra_compile_args=FLAGS),
    # The OpenHaptics servo callback: optional for the package, required by the openhaptics
    # backend, which names it when it is missing.
    Extension("common.hal._hdservo", sources=["common/hal/_hdservo.c"], optional=True,
              extra_compile_args=FLAGS + ["-std=c11"]),
])
