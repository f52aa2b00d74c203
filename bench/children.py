"""Child processes that never outlive the bench process that started them."""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal


def die_with_parent() -> None:  # runs in the child between fork and exec
    """Own process group (a Ctrl-C on the terminal reaches only the parent, which stops the child
    in order), and SIGTERM when the parent thread that started it dies (``PR_SET_PDEATHSIG``)."""
    os.setpgrp()
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
