"""Children that take Ctrl-C as a terminal would deliver it, whatever the test runner inherited."""

from __future__ import annotations

import signal


def interruptible() -> None:
    """``preexec_fn`` of a child a test sends SIGINT to: SIGINT back to its default disposition.

    A shell starts a background job (``./.ci/run &``, ``nohup ... &``) with SIGINT ignored, every child
    inherits that, and a Python started with SIGINT ignored never raises KeyboardInterrupt: the test
    would measure the harness, not the bench (a fresh clone run so failed both Ctrl-C tests).
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)
