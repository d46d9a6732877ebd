"""teleop-doctor's report as a user reads it: each problem's advice said once, and a line for
the compiled servo callback whatever the library's state."""

import os
import subprocess
import sys

import pytest

from daemons import ROOT

pytestmark = pytest.mark.integration


def test_a_missing_library_is_said_once_with_its_fix_and_the_servo_callback_is_checked(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("TELEOP_LIBHD", None)
    r = subprocess.run([sys.executable, "-m", "common.runtime.doctor", "--library", str(tmp_path / "libHD.so")],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1, r.stdout + r.stderr
    out = r.stdout
    assert out.count("install OpenHaptics") == 1 and out.count("TELEOP_LIBHD") == 1, out
    assert "FAIL  HD library" in out and "1 to fix:" in out
    assert any(line.startswith(("ok    servo callback", "FAIL  servo callback")) for line in out.splitlines()), out
