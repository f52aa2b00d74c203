"""Real-time scheduling for a node's loop thread: SCHED_FIFO, a pinned CPU, locked memory; the
process's CPU wake-up latency request (PM QoS); and the recorder's background priority
(:class:`Background`: SCHED_IDLE while the loop flies).

:func:`enter_realtime` is called by the plant and controller nodes on the thread that runs
their loop, after their Zenoh session is open: Zenoh's other threads stay SCHED_OTHER and
unpinned (made FIFO too, at the loop's priority and on its CPU, they stalled the loop in a
measured run: a FIFO thread is never preempted by one of its own priority). Where the process
may not (no root or CAP_SYS_NICE, ``RLIMIT_RTPRIO`` 0, a container without the capability) it
stays SCHED_OTHER and says why: the loop object of the run reports the :class:`RtStatus`.

Both hot paths are event-driven, and neither spins (a spinning FIFO thread would starve its
CPU): the plant's loop thread waits on the condition its command callback notifies, and the
controller's law runs in the callback that delivers the state. Those two callbacks' threads
(zenoh-python's own thread per subscriber: it blocks on its channel and runs the callback, nothing
else) go SCHED_FIFO too, unpinned, when their first message comes: the plant's once its loop
thread is FIFO, at :data:`CALLBACK_PRIORITY`; the controller's in real time, at
:data:`LAW_PRIORITY`. Left SCHED_OTHER, the plant's could be preempted by other processes while it
held the GIL, and the FIFO loop thread then waited for the GIL behind it; a law preempted half-way
is a late answer. Three alternating pairs of 20 s runs each (2026-12-24): the plant's callback
FIFO, 500 Hz p99 812 / 882 / 672 us against 1039 / 1017 / 841 and 1 kHz missed deadlines 20 / 27 /
12 against 30 / 40 / 21 of 20 000; then the law's thread FIFO as well, 500 Hz p99 666 / 673 / 601
us against 831 / 815 / 752 and 1 kHz p99 628 / 601 / 558 against 646 / 731 / 686. Zenoh's own
threads (its network and receive tasks) are *not* made FIFO: made FIFO, they failed every
real-time test of the suite under load (they may busy-wait). Measured on this 2-core machine, this
design beat a plant loop thread polling channels (its sleeps stretch under load, so commands
arrived late) and a controller loop thread blocked on a channel (one more wake-up per tick). The
kernel's RT throttling (``sched_rt_runtime_us``, 95 % by default) keeps a runaway loop from
locking the machine.

:func:`hold_cpu_wakeup_latency` asks the kernel's PM QoS (``/dev/cpu_dma_latency``, as
``cyclictest`` does) for a CPU wake-up latency of 0 while the node process lives: idle CPUs
then stay in their polling idle state instead of halting, so a message that lands on an idle
CPU is taken at once. It takes nothing from a runnable thread (the polling is the idle loop's),
and the kernel drops the request when the process exits. On this 2-vCPU machine (cpuidle
driver ``haltpoll``) the raw back-to-back Zenoh ping-pong went 121 -> 67 us, and the 500 Hz
hover's latency p50 558-931 -> 376-577 us over four alternating pairs (``docs/nodes.md``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import threading
from dataclasses import asdict, dataclass
from typing import Any

from sides.pacing import session_group_nice, set_session_group_nice

#: SCHED_FIFO priority (1-99) of the plant's loop thread: below the kernel's own threads
#: (priority 50 for interrupt threads on PREEMPT_RT). Engineering choice.
PLANT_PRIORITY = 40
#: SCHED_FIFO priority of the plant's command callback's thread, once its loop thread is FIFO: one
#: below the loop thread, which thus preempts it. Engineering choice (measured: docs/nodes.md).
CALLBACK_PRIORITY = PLANT_PRIORITY - 1
#: SCHED_FIFO priority of the controller's law thread in real time (the thread of its state
#: callback): below both plant threads, which thus preempt it on a shared CPU. Engineering choice.
LAW_PRIORITY = CALLBACK_PRIORITY - 1
_MCL_CURRENT, _MCL_FUTURE = 1, 2
#: [us] The CPU wake-up latency a real-time node asks for: 0, idle CPUs poll (engineering choice,
#: the usual one of real-time Linux measurements).
CPU_WAKEUP_LATENCY_US = 0
_PM_QOS = "/dev/cpu_dma_latency"
#: The process's PM QoS request once made: ([us] held, or None if refused; why not). Its file
#: descriptor stays open until the process exits (closing it withdraws the request).
_held: tuple[int | None, str] | None = None
#: Why the process's memory could not be locked ("" once locked; None: not tried yet).
_locked: str | None = None


@dataclass(frozen=True)
class RtStatus:
    """Which scheduling the process got, and why not the real-time one when it did not."""

    policy: str  # "SCHED_FIFO" or "SCHED_OTHER"
    priority: int
    cpus: tuple[int, ...]
    memory_locked: bool
    why_not: str = ""
    #: The calling thread's nice value (``sides.pacing.raise_priority``).
    nice: int = 0
    #: [us] The CPU wake-up latency this process holds the kernel to (PM QoS); None: none
    #: requested, or refused (``why_not`` says why).
    cpu_wakeup_latency_us: int | None = None
    #: The nice value of the process's session CPU group (``sides.pacing.session_group_nice``);
    #: None where the kernel shares the CPUs by thread only.
    group_nice: int | None = None

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["cpus"] = list(self.cpus)
        return d


def enter_realtime(
    priority: int, cpu: int | None = None, *, enabled: bool = True, off_reason: str = "--no-rt"
) -> RtStatus:
    """Make the calling thread SCHED_FIFO at ``priority``, pinned to ``cpu`` (if given and
    present), with the process's memory locked; every step that is not permitted is skipped and
    named in ``why_not``. ``enabled=False`` only reports, with ``off_reason`` as the reason."""
    reasons: list[str] = []
    cpus = tuple(sorted(os.sched_getaffinity(0)))
    nice = os.getpriority(os.PRIO_PROCESS, 0)
    qos = held_cpu_wakeup_latency(reasons)
    group = session_group_nice()
    if not enabled:
        return RtStatus("SCHED_OTHER", 0, cpus, False, "; ".join([off_reason, *reasons]), nice, qos, group)
    if cpu is not None and cpu in cpus and len(cpus) > 1:
        try:
            os.sched_setaffinity(0, {cpu})
            cpus = (cpu,)
        except OSError as exc:
            reasons.append(f"pinning to CPU {cpu}: {exc.strerror}")
    policy, prio = "SCHED_OTHER", 0
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        policy, prio = "SCHED_FIFO", priority
    except OSError as exc:  # EPERM without root / CAP_SYS_NICE / RLIMIT_RTPRIO
        reasons.append(
            f"SCHED_FIFO: {exc.strerror} (needs root, CAP_SYS_NICE or RLIMIT_RTPRIO >= {priority})"
        )
    locked = _lock_memory(reasons)
    return RtStatus(policy, prio, cpus, locked, "; ".join(reasons), nice, qos, group)


def hold_cpu_wakeup_latency(us: int = CPU_WAKEUP_LATENCY_US) -> str:
    """Ask the kernel's PM QoS for ``us`` of CPU wake-up latency until this process exits (a
    node's command line calls it once with ``--rt``, in real time and in lockstep: a lockstep tick is
    a round trip, its wake-ups most of it). Returns "" or why not
    (``/dev/cpu_dma_latency`` is root's; the run goes on without the request)."""
    global _held
    if _held is None:
        try:
            fd = os.open(_PM_QOS, os.O_WRONLY | os.O_CLOEXEC)
        except OSError as exc:
            _held = (None, f"CPU wake-up latency: {_PM_QOS}: {exc.strerror}")
        else:
            try:
                os.write(fd, int(us).to_bytes(4, "little", signed=True))
                _held = (int(us), "")  # the descriptor stays open: the request lasts the process
            except OSError as exc:
                os.close(fd)
                _held = (None, f"CPU wake-up latency: writing {_PM_QOS}: {exc.strerror}")
    return _held[1]


def held_cpu_wakeup_latency(reasons: list[str] | None = None) -> int | None:
    """[us] The wake-up latency this process holds the kernel to (None: not requested, or
    refused, whose reason is then appended to ``reasons``)."""
    if _held is None:
        return None
    if _held[0] is None and reasons is not None:
        reasons.append(_held[1])
    return _held[0]


def lock_memory() -> str:
    """Lock the process's memory, present and future (``mlockall``), once per process; returns
    "" or why not. It faults in every mapped page (about 0.1 s in a node process here), so a
    node calls it before its loop, never on a thread that must answer in time."""
    global _locked
    if _locked is None:
        name = ctypes.util.find_library("c")
        if name is None:
            _locked = "mlockall: no libc"
        else:
            libc = ctypes.CDLL(name, use_errno=True)
            failed = libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0
            _locked = f"mlockall: {os.strerror(ctypes.get_errno())} (RLIMIT_MEMLOCK)" if failed else ""
    return _locked


def _lock_memory(reasons: list[str]) -> bool:
    why = lock_memory()
    if why:
        reasons.append(why)
    return not why


def is_realtime() -> bool:
    """Whether this thread runs SCHED_FIFO (the loops must not spin then)."""
    return os.sched_getscheduler(0) == os.SCHED_FIFO


class Background:
    """A process that must never delay the loop, but must keep up on average: the recorder.

    :meth:`enter`, at start-up, adds ``nice`` to the niceness of every thread of the process
    (the threads started at import, Rerun's among them, too) and of those started afterwards
    (Zenoh's, a live viewer's process), raises its session CPU group's nice to ``nice`` where it
    leads its session (``bench up`` starts it in one of its own: a group of SCHED_IDLE threads
    alone still takes a whole group's share from the other sessions), and tries on a throwaway
    thread whether the process could leave ``SCHED_IDLE`` again. :meth:`idle`, once the recorder's
    session and viewer are up, makes the calling thread ``SCHED_IDLE``, and the threads it starts
    afterwards inherit it: the thread
    that decodes and writes, most of the recorder's CPU. A loop thread that wakes on a CPU where a
    nice-10 recorder runs waits for the scheduler's wake-up granularity (about a millisecond on
    this kernel); it preempts a ``SCHED_IDLE`` one at once. Zenoh's receive threads stay
    SCHED_OTHER at the nice value, so samples always reach the recorder's channel (minutes deep)
    and the plant's puts never wait on a starved recorder.

    A ``SCHED_IDLE`` thread gets almost nothing while other work keeps every CPU busy (several
    jobs of ``bench serve`` side by side), so :meth:`catch_up` puts every thread back to
    SCHED_OTHER at its nice value, and its session group back to the nice it had, for good: the
    recorder calls it when it falls behind, when the run has ended and when it closes (its tail and
    footer then cannot starve).

    Leaving ``SCHED_IDLE`` needs CAP_SYS_NICE or an ``RLIMIT_NICE`` that allows the nice value
    (Linux's ``can_nice``): where the trial is refused, :meth:`idle` does nothing rather than
    enter what it could not leave, and ``why_not`` says why.
    """

    def __init__(self, nice: int) -> None:
        self.nice = nice
        self.policy = "SCHED_OTHER"
        #: Why it went back to SCHED_OTHER ("" while SCHED_IDLE, or if never in it).
        self.caught_up = ""
        self.why_not = ""
        self._may_idle = False
        #: The session group's nice before :meth:`enter` raised it (None: left as it was).
        self._group_before: int | None = None

    def enter(self) -> dict[str, Any]:
        """Lower every thread's priority by ``nice`` and try whether SCHED_IDLE could be left
        again; returns :meth:`as_dict`."""
        target = os.getpriority(os.PRIO_PROCESS, 0) + self.nice
        for tid in _threads():
            try:
                os.setpriority(os.PRIO_PROCESS, tid, max(target, os.getpriority(os.PRIO_PROCESS, tid)))
            except ProcessLookupError:  # a thread that just ended
                pass
            except OSError as exc:
                self.why_not = f"nice +{self.nice}: {exc.strerror}"
        group = session_group_nice()
        if group is not None and group < self.nice and not set_session_group_nice(self.nice):
            self._group_before = group
        if not hasattr(os, "SCHED_IDLE"):
            self.why_not = "no SCHED_IDLE on this platform"
            return self.as_dict()
        probe: list[str] = []
        t = threading.Thread(target=lambda: probe.append(_idle_round_trip()), name="sched-idle-probe")
        t.start()  # a new thread inherits the nice value just set: the probe asks what the process will
        t.join()
        self.why_not = self.why_not or probe[0]
        self._may_idle = not probe[0]
        return self.as_dict()

    def idle(self) -> str:
        """The calling thread (and the threads it starts afterwards) SCHED_IDLE, where the trial of
        :meth:`enter` passed; returns the policy in force."""
        if self._may_idle and not self.caught_up:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
            self.policy = "SCHED_IDLE"
        return self.policy

    def catch_up(self, why: str) -> None:
        """Every thread of the process back to SCHED_OTHER (once; a no-op unless :meth:`idle` took)."""
        if self._group_before is not None:
            set_session_group_nice(self._group_before)
            self._group_before = None
        if self.policy != "SCHED_IDLE":
            return
        for tid in _threads():
            try:
                if os.sched_getscheduler(tid) == os.SCHED_IDLE:
                    os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            except (ProcessLookupError, PermissionError):  # a thread that just ended; refused (probed)
                pass
        self.policy, self.caught_up = "SCHED_OTHER", why

    def as_dict(self) -> dict[str, Any]:
        return {
            **{k: getattr(self, k) for k in ("policy", "nice", "caught_up", "why_not")},
            "group_nice": session_group_nice(),
        }


def _threads() -> list[int]:
    """The thread ids of this process (Linux ``/proc``; elsewhere the calling thread, 0)."""
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except FileNotFoundError:
        return [0]


def _idle_round_trip() -> str:
    """On a throwaway thread: enter SCHED_IDLE and leave it. "" or why not."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except OSError as exc:
        return f"SCHED_IDLE: {exc.strerror}"
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except OSError as exc:
        return f"SCHED_IDLE could not be left again ({exc.strerror}: needs CAP_SYS_NICE or RLIMIT_NICE)"
    return ""
