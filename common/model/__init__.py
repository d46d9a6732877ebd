"""Layer 0, the model: the Phantom Omni's dynamics (M, C, N), kinematics and joint limits
(``dynamics``), their C twin (``omni.h``) and the switch between compiled and Python
kernels (``kernels``).  Imports nothing else of the project."""

from . import compiled as _compiled

_compiled.install()  # before any module of the compiled group (common.model.compiled) is imported
