"""The progress bar of the experiment commands (tqdm on stderr), sized to the terminal: an
unsized pseudo-terminal reports 0 columns, and tqdm then draws nothing useful, so the size
is read from ``shutil.get_terminal_size`` (80 x 24 when the terminal says nothing).  The
callers show it on a terminal only; in a pipe they log plain lines."""

from __future__ import annotations

import shutil
import sys


def terminal_bar(total, **kw):
    from tqdm import tqdm
    size = shutil.get_terminal_size()
    return tqdm(total=total, file=sys.stderr, ncols=size.columns, nrows=size.lines, **kw)
