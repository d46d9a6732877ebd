# The compiled kernels are optional: without a C compiler the package still installs and
# the same code runs in Python.  common/model/_plant.c is the simulator's physics step,
# common/model/_wire.c the datagram decoder,
# common/model/_control.c the control core's computed torque and tracking filter (these two take
# the model's formulas from common/model/omni.h), and tests hold each equal to its Python
# reference; common/hal/_hdservo.c is the OpenHaptics servo callback.  -ffp-contract=off: no fused multiply-add where Python rounds twice.
from setuptools import Extension, setup

FLAGS = ["-O2", "-ffp-contract=off"]
HEADERS = ["common/model/omni.h"]

setup(ext_modules=[
    Extension("common.model._plant", sources=["common/model/_plant.c"], depends=HEADERS,
              include_dirs=["common/model"], optional=True, extra_compile_args=FLAGS),
    Extension("common.model._control", sources=["common/model/_control.c"], depends=HEADERS,
              include_dirs=["common/model"], optional=True, extra_compile_args=FLAGS),
    Extension("common.model._wire", sources=["common/model/_wire.c"], optional=True, extra_compile_args=FLAGS),
    # The OpenHaptics servo callback: optional for the package, required by the openhaptics
    # backend, which names it when it is missing.
    Extension("common.hal._hdservo", sources=["common/hal/_hdservo.c"], optional=True,
              extra_compile_args=FLAGS + ["-std=c11"]),
])
