"""Child processes that never outlive the bench process that started them."""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal

from sides.pacing import session_group_nice, set_session_group_nice


def die_with_parent() -> None:  # runs in the child between fork and exec
    """Own session, hence own process group (a Ctrl-C on the terminal reaches only the parent,
    which stops the child in order) and own session CPU group where the kernel shares the CPUs
    between sessions (:data:`sides.pacing.AUTOGROUP`), at the parent's group nice: a real-time node
    then sets its own group's (``sides.pacing.raise_priority``) instead of sharing one with `bench
    up`, the recorder and everything else of the parent's session, and the child of a service run
    in the background stays in the background. SIGTERM when the parent thread that started it
    dies (``PR_SET_PDEATHSIG``)."""
    nice = session_group_nice()
    os.setsid()
    if nice:
        set_session_group_nice(nice)  # a lower one than the parent's may be refused: then 0
    with contextlib.suppress(Exception):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
