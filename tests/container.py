"""The container engine of this machine, for the compose tests, and the image built beside
the suite.

``make test`` sets ``TELEOP_PREBUILD_IMAGE=1``: the controlling pytest process then starts
the compose image's build at once, in the background (``start_prebuild``), and the compose
test waits for it (``wait_for_prebuild``) before its own ``compose build``, which then finds
every layer cached.  The image's build is mostly the C of the loop's modules compiled at -O3
(docs/performance.md): made first, it overlaps the suite's tests that wait on daemons
running in real time, instead of holding up the one worker that reaches the compose test."""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PREBUILT = "TELEOP_IMAGE_PREBUILT"  # the file the background build writes its exit code to


def compose_command() -> list[str] | None:
    """The compose command of this machine, if a container engine answers."""
    docker = shutil.which("docker")
    if docker is None or subprocess.run([docker, "info"], capture_output=True).returncode != 0:
        return None
    if subprocess.run([docker, "compose", "version"], capture_output=True).returncode == 0:
        return [docker, "compose"]
    v1 = shutil.which("docker-compose")
    return [v1] if v1 else None


def start_prebuild() -> subprocess.Popen | None:
    """The compose image's build, started in the background (None where no engine answers).
    Its exit code goes to the file named by ``TELEOP_IMAGE_PREBUILT`` (set here, inherited by
    the test workers), its output beside it."""
    cmd = compose_command()
    if cmd is None:
        return None
    where = Path(tempfile.mkdtemp(prefix="teleop-image-"))
    done, log = where / "exit_code", where / "build.log"
    os.environ[PREBUILT] = str(done)
    build = shlex.join(cmd + ["-f", str(ROOT / "docker-compose.yml"), "build", "master"])
    log_, tmp, done_ = shlex.quote(str(log)), shlex.quote(f"{done}.tmp"), shlex.quote(str(done))
    return subprocess.Popen(["sh", "-c", f"{build} > {log_} 2>&1; echo $? > {tmp} && mv {tmp} {done_}"],
                            cwd=ROOT, start_new_session=True, stdin=subprocess.DEVNULL)


def wait_for_prebuild(timeout_s: float = 900.0) -> str:
    """Wait for the background build, if the suite started one; what it did, for the test's
    messages ("" where none was started).  Its failure is not the test's: the test's own
    build then says what is wrong."""
    done = os.environ.get(PREBUILT)
    if not done:
        return ""
    end = time.monotonic() + timeout_s
    while not os.path.exists(done):
        if time.monotonic() > end:
            return f"the background image build did not end within {timeout_s:.0f} s"
        time.sleep(0.5)
    code = Path(done).read_text().strip()
    return f"background image build exited {code}"
