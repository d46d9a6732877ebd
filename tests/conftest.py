"""Test tiers: ``unit`` (in memory, no process or socket of the project's own), ``integration``
(real processes, sockets, files, a compiled fake library, a container engine) and ``slow``
(whole-scenario runs); ``bench`` (tests/test_bench.py: the benchmark scripts run) is a tier of
its own, out of ``make test``.  A test without a tier mark is a unit test.  ``make test`` runs
all but ``bench``; ``make test-fast`` the unit tier; ``make test-bench`` the benchmarks.

Hypothesis profiles: ``default`` (few examples: a property test that names its own count,
``@settings(max_examples=3000)``, runs a thirtieth of it, at least 25), and ``thorough``
(every test its own count, at least 500), chosen with ``TELEOP_HYPOTHESIS=thorough``
(``make test-thorough``, which CI runs after ``make test``).  A test that draws its own
random cases scales its count the same way, with ``examples(n)``."""

import os
import sys
from pathlib import Path

import pytest
from hypothesis import settings as hypothesis_settings

PROFILE = os.environ.get("TELEOP_HYPOTHESIS", "default")
DEFAULT_FLOOR, DEFAULT_SHARE, THOROUGH_FLOOR = 25, 30, 500
hypothesis_settings.register_profile("default", max_examples=DEFAULT_FLOOR, deadline=None)
hypothesis_settings.register_profile("thorough", max_examples=THOROUGH_FLOOR, deadline=None)
if PROFILE not in ("default", "thorough"):
    raise pytest.UsageError(f"TELEOP_HYPOTHESIS: default or thorough, got {PROFILE!r}")
hypothesis_settings.load_profile(PROFILE)

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
os.chdir(ROOT)  # config paths in the tests are relative to the project


def examples(named: int) -> int:
    """How many examples a property test that names ``named`` runs under the profile; a
    test that draws its own cases (not through hypothesis) asks it too
    (``from conftest import examples``)."""
    if PROFILE == "thorough":
        return max(named, THOROUGH_FLOOR)
    return min(named, max(DEFAULT_FLOOR, named // DEFAULT_SHARE))


_PREBUILD = []


def pytest_configure(config):
    # make test's compose image, built beside the suite (tests/container.py); the controlling
    # process only (an xdist worker has workerinput), before the workers start
    if os.environ.get("TELEOP_PREBUILD_IMAGE") == "1" and not hasattr(config, "workerinput"):
        from container import start_prebuild
        proc = start_prebuild()
        if proc is not None:
            _PREBUILD.append(proc)


def pytest_unconfigure(config):
    for proc in _PREBUILD:  # (a suite cut short: the build is not left running)
        if proc.poll() is None:
            import signal
            os.killpg(proc.pid, signal.SIGTERM)  # (its own session: the shell and the compose build)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if not any(item.get_closest_marker(m) for m in ("integration", "slow", "bench")):
            item.add_marker(pytest.mark.unit)
        # a test's own @settings outranks the profile: its count is scaled here instead
        # (hypothesis reads the settings from the test when it runs)
        fn = getattr(item, "obj", None)
        own = getattr(fn, "_hypothesis_internal_use_settings", None)
        if own is not None and getattr(fn, "is_hypothesis_test", False):
            fn._hypothesis_internal_use_settings = hypothesis_settings(own, max_examples=examples(own.max_examples))
