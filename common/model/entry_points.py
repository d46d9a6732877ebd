"""The installed distributions' entry points of one group, read without importlib.metadata.

Every command reads the groups ``omni_teleop.schemes`` and ``omni_teleop.devices`` to find its
plug-ins.  ``importlib.metadata`` costs a command some 40 ms to do so (36 ms to import it, for
the email parser, zipfile and csv it brings; 4-6 ms per scan of a venv of 60 distributions),
about 3 % of a 45 s virtual run's whole command.  What it reads is simple and specified: each
directory on ``sys.path`` holds one ``NAME-VERSION.dist-info`` (or ``NAME.egg-info``) folder per
installed distribution, the first one found of a name is the installed one, and its
``entry_points.txt`` is an INI file whose sections are the groups and whose lines are
``name = module:attr`` (PyPA, "Entry points specification"; "Recording installed projects").
This module reads exactly that, as ``importlib.metadata.entry_points(group=...)`` does
(Python 3.11's ``_unique``, ``Prepared.normalize`` and ``Sectioned``), and hands over to it
where the path holds anything else (a zip archive, a finder of its own on ``sys.meta_path``).
``tests/test_entry_points.py`` holds the two to the same answer.
"""

from __future__ import annotations

import os
import re
import sys

_NORMALIZE = re.compile(r"[-_.]+")


def _normalized(name: str) -> str:
    return _NORMALIZE.sub("_", name).lower()


def _metadata_dirs() -> list[str] | None:
    """Each installed distribution's metadata folder, the first of its name on ``sys.path``,
    in importlib.metadata's order (``sys.path``'s, then each folder's listing); None where
    importlib.metadata would look somewhere this reader does not."""
    from importlib.machinery import PathFinder

    for finder in sys.meta_path:
        # the standard path finder's distributions are the folders read below; another finder
        # that names distributions of its own is only known to importlib.metadata
        if finder is not PathFinder and getattr(finder, "find_distributions", None) is not None:
            return None
    seen: set[str] = set()
    dirs: list[str] = []
    for entry in sys.path:
        root = entry or "."
        if os.path.basename(root).lower().endswith(".egg"):
            return None  # an egg on the path: its EGG-INFO, which importlib.metadata reads
        try:
            names = os.listdir(root)
        except NotADirectoryError:
            return None  # a zip archive on the path: importlib.metadata reads inside it
        except OSError:
            continue  # (as importlib.metadata: a missing or unreadable entry holds nothing)
        for n in names:
            if not n.lower().endswith((".dist-info", ".egg-info")):
                continue
            key = _normalized(n.rpartition(".")[0].partition("-")[0])
            if key not in seen:
                seen.add(key)
                dirs.append(os.path.join(root, n))
    return dirs


def entry_points(group: str) -> dict[str, str]:
    """``name -> "module:attr"`` of every entry point of ``group`` among the installed
    distributions; where two declare one name, the later (as a dict of
    ``importlib.metadata.entry_points(group=group)`` keeps it)."""
    dirs = _metadata_dirs()
    if dirs is None:
        from importlib.metadata import entry_points as everywhere
        return {ep.name: ep.value for ep in everywhere(group=group)}
    found: dict[str, str] = {}
    for d in dirs:
        try:
            with open(os.path.join(d, "entry_points.txt"), encoding="utf-8") as f:
                text = f.read()
        except (OSError, UnicodeDecodeError):
            continue  # (an egg-info file rather than a folder, or a distribution without entry points)
        section = None
        for raw in text.splitlines():
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            if line.startswith("[") and line.endswith("]"):
                section = line.strip("[]")
                continue
            if section == group:
                name, sep, value = line.partition("=")
                if sep:  # (importlib.metadata raises on a line without one)
                    found[name.strip()] = value.strip()
    return found


def load(value: str):
    """The object an entry point's value names: ``module``, ``module:attr`` or
    ``module:attr.sub``, extras (``[extra]``) ignored, as ``EntryPoint.load``."""
    import importlib

    target = value.partition("[")[0].strip()
    module, _, attrs = target.partition(":")
    obj = importlib.import_module(module.strip())
    for attr in filter(None, attrs.strip().split(".")):
        obj = getattr(obj, attr)
    return obj
