"""Test tiers: ``unit`` (in memory, no process or socket of the project's own), ``integration``
(real processes, sockets, files, a compiled fake library, a container engine) and ``slow``
(whole-scenario runs).  A test without a tier mark is a unit test.  ``make test`` runs all;
``make test-fast`` the unit tier."""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
os.chdir(ROOT)  # config paths in the tests are relative to the project


def pytest_collection_modifyitems(config, items):
    for item in items:
        if not any(item.get_closest_marker(m) for m in ("integration", "slow")):
            item.add_marker(pytest.mark.unit)
