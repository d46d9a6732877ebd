# The compiled kernels are optional: without a C compiler the package still installs and
# the same code runs in Python.  common/_plant.c is the simulator's physics step,
# common/_ctc.c the control core's computed torque and tracking filter; tests hold each
# equal to its Python reference.  -ffp-contract=off: no fused multiply-add where Python
# rounds twice.
from setuptools import Extension, setup

FLAGS = ["-O2", "-ffp-contract=off"]

setup(ext_modules=[
    Extension("common._plant", sources=["common/_plant.c"], optional=True, extra_compile_args=FLAGS),
    Extension("common._ctc", sources=["common/_ctc.c"], optional=True, extra_compile_args=FLAGS),
])
