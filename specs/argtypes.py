"""``argparse`` types for the numeric flags of every command: a value that parses but makes no sense
(``nan``, ``inf``, a negative timeout) is a usage error (exit 2) naming the flag, never a silently
disabled check. ``--watchdog-s nan`` used to turn the plant's watchdog off."""

from __future__ import annotations

import argparse
import math


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number")
    return value


def positive_seconds(text: str) -> float:
    """A duration in seconds, finite and > 0 (timeouts, periods)."""
    value = _finite(text)
    if value <= 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0 s")
    return value


def nonnegative_seconds(text: str) -> float:
    """A duration in seconds, finite and >= 0 (grace periods, where 0 means none)."""
    value = _finite(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0 s")
    return value
