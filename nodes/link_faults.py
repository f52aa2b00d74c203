"""What ``bench link`` does to each crossing of the link (pure: no clock, no Zenoh), and its flags.

Light on purpose: ``bench --help`` builds the ``link`` parser from :class:`LinkFaults` without
importing Zenoh (``nodes/link.py`` is the bridge itself).
"""

from __future__ import annotations

import argparse
import random
from dataclasses import dataclass, field
from typing import Any

from specs import check_ranges, param


@dataclass(frozen=True, slots=True)
class LinkFaults:
    """What the link does to each crossing (one sample, query or reply, one way)."""

    delay_ms: float = param(0.0, doc="one-way delay of every crossing", unit="ms", min=0, max=10_000,
                            source="bench choice")  # fmt: skip
    jitter_ms: float = param(0.0, doc="extra delay, uniform in [0, jitter] per crossing; order kept",
                             unit="ms", min=0, max=10_000, source="bench choice")  # fmt: skip
    loss: float = param(0.0, doc="probability that a crossing is lost", min=0, max=1, open_max=True,
                        source="bench choice")  # fmt: skip
    duplicate: float = param(0.0, doc="probability that a sample crosses twice", min=0, max=1,
                             source="bench choice")  # fmt: skip
    reorder: float = param(0.0, doc="probability that a crossing is held back by reorder_ms", min=0, max=1,
                           source="bench choice")  # fmt: skip
    reorder_ms: float = param(5.0, doc="how long a reordered crossing is held back", unit="ms", min=0,
                              max=10_000, open_min=True, source="bench choice")  # fmt: skip
    seed: int = 0

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass
class FaultPlan:
    """The fate of each crossing of one direction: when it arrives (twice if duplicated), or never.

    Pure (no clock, no Zenoh): ``now_s`` is given. Arrival times are monotone except for the
    crossings chosen for reordering, which skip the ordering and arrive ``reorder_ms`` late.
    """

    faults: LinkFaults
    rng: random.Random
    passed: int = 0
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    _last_due: float = field(default=float("-inf"), repr=False)

    def due(self, now_s: float) -> list[float]:
        """Arrival times [s] of this crossing: ``[]`` lost, one, or two (duplicated)."""
        f, r = self.faults, self.rng
        if f.loss and r.random() < f.loss:
            self.lost += 1
            return []
        t = now_s + (f.delay_ms + (r.uniform(0.0, f.jitter_ms) if f.jitter_ms else 0.0)) / 1e3
        if f.reorder and r.random() < f.reorder:
            self.reordered += 1
            t += f.reorder_ms / 1e3  # not clamped: what comes after it may arrive first
        else:
            t = max(t, self._last_due)
            self._last_due = t
        self.passed += 1
        if f.duplicate and r.random() < f.duplicate:
            self.duplicated += 1
            return [t, t]
        return [t]

    def counts(self) -> dict[str, int]:
        return {
            "passed": self.passed,
            "lost": self.lost,
            "duplicated": self.duplicated,
            "reordered": self.reordered,
        }


def add_link_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``bench link``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "link", help="rehearse a bad link: a fault-injecting bridge between two Zenoh networks"
    )
    p.add_argument("--connect", required=True, metavar="ENDPOINT",
                   help="the bench's router (the one `bench up --connect` uses); loopback")  # fmt: skip
    p.add_argument("--listen", required=True, metavar="ENDPOINT",
                   help="the far side's router, hosted here: far nodes connect to it; loopback")  # fmt: skip
    for f in LinkFaults.__dataclass_fields__.values():
        if f.name == "seed":
            p.add_argument("--seed", type=int, default=0, help="seed of the fault draws")
            continue
        md = f.metadata
        unit = f" [{md['unit']}]" if md.get("unit") else ""
        p.add_argument(f"--{f.name.replace('_', '-')}", type=float, default=f.default,
                       help=f"{md['doc']}{unit} (default {f.default})")  # fmt: skip
    return p
