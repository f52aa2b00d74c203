"""Counting dropped messages by reason, and logging them once per burst.

A node that receives garbage at 1 kHz must neither flood its log nor hide the problem. A
:class:`RejectCounter` counts every rejection under its reason (``RejectError.reason``) and
logs one warning at the start of each burst of a reason; while the burst goes on it stays
quiet, except for a reminder every ``relog_s`` carrying the number of suppressed rejections.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from bus.errors import RejectError

_LOG = logging.getLogger("bus.rejects")


@dataclass(slots=True)
class _ReasonState:
    count: int = 0
    last_s: float = -math.inf
    last_log_s: float = -math.inf
    suppressed: int = 0


class RejectCounter:
    """Count rejections per reason; rate-limit their logging (one line per burst).

    Parameters
    ----------
    node : str
        Name of the owning node, put in every log line.
    logger : logging.Logger, optional
        Where warnings go (default ``bus.rejects``).
    burst_gap_s : float
        [s] A rejection that follows the previous one of the same reason by at least this
        much starts a new burst and is logged. Engineering choice: 1 s, far above any
        control period, so a steady stream counts as one burst.
    relog_s : float
        [s] During a long burst, log a reminder (with the suppressed count) at most this
        often. Engineering choice: 10 s.
    clock : callable returning float
        [s] Monotonic clock; injected so tests drive time (default ``time.monotonic``).

    Examples
    --------
    >>> from bus.errors import ChecksumError
    >>> rc = RejectCounter("plant")
    >>> rc.reject(ChecksumError("CRC-32 mismatch"))
    True
    >>> rc.counts["checksum"]
    1
    """

    def __init__(
        self,
        node: str,
        logger: logging.Logger | None = None,
        *,
        burst_gap_s: float = 1.0,
        relog_s: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(burst_gap_s) and burst_gap_s > 0.0):
            raise ValueError(f"burst_gap_s={burst_gap_s} must be finite and > 0")
        if not (math.isfinite(relog_s) and relog_s >= burst_gap_s):
            raise ValueError(f"relog_s={relog_s} must be finite and >= burst_gap_s")
        self.node = node
        self._logger = logger if logger is not None else _LOG
        self._burst_gap_s = burst_gap_s
        self._relog_s = relog_s
        self._clock = clock
        self._reasons: dict[str, _ReasonState] = {}
        # Shared by a node's subscriber and queryable callbacks, which Zenoh may run on
        # different threads.
        self._lock = threading.Lock()

    def reject(self, error: RejectError | str, detail: str = "") -> bool:
        """Count one rejection; log it if it starts a burst (or a reminder is due).

        Parameters
        ----------
        error : RejectError or str
            The exception that caused the drop (its ``reason`` is the counter key and its
            text the detail), or a bare reason string.
        detail : str
            Extra text for the log line (e.g. the key expression).

        Returns
        -------
        bool
            True if this call wrote a log line.
        """
        if isinstance(error, RejectError):
            reason = error.reason
            text = str(error) if not detail else f"{detail}: {error}"
        else:
            reason = str(error)
            text = detail
        with self._lock:
            now = self._clock()
            st = self._reasons.setdefault(reason, _ReasonState())
            st.count += 1
            new_burst = now - st.last_s >= self._burst_gap_s
            reminder = now - st.last_log_s >= self._relog_s
            st.last_s = now
            if not (new_burst or reminder):
                st.suppressed += 1
                return False
            suppressed, count = st.suppressed, st.count
            st.suppressed = 0
            st.last_log_s = now
        extra = f"; {suppressed} more suppressed since the last report" if suppressed else ""
        self._logger.warning(
            "%s: dropped message (%s): %s%s; %d %s rejections in total",
            self.node,
            reason,
            text,
            extra,
            count,
            reason,
        )
        return True

    @property
    def counts(self) -> Mapping[str, int]:
        """Rejections so far by reason (a fresh dict)."""
        with self._lock:
            return {reason: st.count for reason, st in self._reasons.items()}

    @property
    def total(self) -> int:
        """All rejections so far (what ``HealthMsg.rejected`` reports)."""
        with self._lock:
            return sum(st.count for st in self._reasons.values())

    def summary(self) -> str:
        """One line such as ``"checksum=3 range=1"`` (empty string when nothing was rejected)."""
        return " ".join(f"{reason}={n}" for reason, n in sorted(self.counts.items()))
