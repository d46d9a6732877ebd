"""Ports a daemon or a runner claims at its start, before any work: a busy one is the one line
of a refused start (``StartError``, exit 2), never a traceback from the process that would
have served it later."""

from __future__ import annotations

import errno
import socket

from ..settings.cli import StartError

FOXGLOVE_HOST = "127.0.0.1"  # where the live view is served (mcap_trace.FoxgloveSink)


def claim_tcp_port(host: str, port: int, flag: str) -> None:
    """StartError naming the port when a server cannot listen on it (another process does).
    The port is bound and let go here, at the start, so that the writer process that serves
    it later finds it free but for a race with a new-comer (which the writer's own failure,
    ending the daemon non-zero, then reports)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server does: TIME_WAIT is no owner
        s.bind((host, port))
        s.listen(1)
    except OSError as exc:
        hint = " (the port is in use: is another daemon or viewer serving it?)" if exc.errno == errno.EADDRINUSE else ""
        raise StartError(f"cannot serve {flag} {port} on {host}: {exc.strerror or exc}{hint}") from None
    finally:
        s.close()
