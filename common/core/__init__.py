"""Layer 2, the control core, without I/O: messages, control laws (``control``), estimation,
safety tables, the master and slave cores (``cores``), the wire protocol endpoint with its
hello and peer-restart policy (``protocol``), the injected-delay line (``delay``) and the
side (``side``): one object per role that runs a tick.  Every time-dependent call takes
``now``; nothing here opens a socket, reads a clock or starts an event loop."""

# common.model's import runs compiled.install() before any module of this package is
# imported: a stale compiled module never runs
from .. import model as _model  # noqa: F401
