"""The flight adapter's own logic without a vehicle: its teardown and its envelope watch.

It never destroys MAVSDK under a call still running in one of its threads: MAVSDK's destroy drops
a pending command unanswered, and Python joins every executor thread at exit, so a plant node once
wrote its outcome and then never exited (flight/adapter.py, CallPool). These tests stand recording
fakes in for MAVSDK (no vehicle, no sockets) and run real blocking calls through the adapter's
pool, the way MAVSDK's asyncio API does (``run_in_executor(None, ...)``).
"""

from __future__ import annotations

import asyncio
import threading

import pytest

import flight.adapter as fa_mod
from flight.adapter import CallPool, FlightAdapter, OffboardEnd


class _FakeMavsdk:
    def __init__(self, call_done: threading.Event) -> None:
        self.call_done = call_done
        self.destroyed: list[bool] = []  # per destroy: had the call finished by then?

    def destroy(self) -> None:
        self.destroyed.append(self.call_done.is_set())


def _adapter_on_fake_mavsdk() -> tuple[FlightAdapter, _FakeMavsdk, list[tuple[str, str]]]:
    """An adapter as connect() leaves it (its CallPool the loop's default executor), on a fake
    MAVSDK; with the events it reports."""
    events: list[tuple[str, str]] = []
    fa = FlightAdapter(on_event=lambda kind, msg: events.append((kind, msg)))
    loop = asyncio.get_running_loop()
    fa._loop = loop
    fa._pool = CallPool()  # as connect() does, before any MAVSDK call
    loop.set_default_executor(fa._pool)
    fake = _FakeMavsdk(threading.Event())
    fa._mavsdk = fake
    return fa, fake, events


async def _abandoned_call(release_after_s: float, call_done: threading.Event) -> threading.Event:
    """Start a blocking call through the default executor and abandon its await, as a timed-out
    take-back does (``asyncio.wait_for`` cancels the await; the thread runs on)."""
    release = threading.Event()

    def blocking_command() -> None:  # a MAVSDK command waiting for the vehicle's answer
        release.wait(10.0)
        call_done.set()

    threading.Timer(release_after_s, release.set).start()
    with pytest.raises(TimeoutError):
        await asyncio.wait_for(asyncio.get_running_loop().run_in_executor(None, blocking_command), 0.05)
    return release


def test_close_waits_for_an_abandoned_call_before_it_destroys_mavsdk() -> None:
    async def main() -> tuple[list[bool], list[tuple[str, str]], int]:
        fa, fake, events = _adapter_on_fake_mavsdk()
        await _abandoned_call(0.3, fake.call_done)
        pool = fa._pool
        assert pool is not None and len(pool.running()) == 1
        await fa.close()
        return fake.destroyed, events, len(pool.running())

    destroyed, events, left = asyncio.run(main())
    assert destroyed == [True], "MAVSDK was destroyed while the call still waited for its answer"
    assert left == 0 and not [k for k, _ in events if k == "mavsdk_not_released"]


def test_a_call_outliving_the_drain_bound_leaves_mavsdk_undestroyed_and_says_so(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(fa_mod, "CALL_DRAIN_S", 0.2)

    async def main() -> tuple[list[bool], list[tuple[str, str]], FlightAdapter]:
        fa, fake, events = _adapter_on_fake_mavsdk()
        release = await _abandoned_call(5.0, fake.call_done)
        await fa.close()  # returns after the drain bound, the call still running
        release.set()  # let the thread end, as MAVSDK's own timeout would
        return fake.destroyed, events, fa

    destroyed, events, fa = asyncio.run(main())
    assert destroyed == []
    kinds = [k for k, _ in events]
    assert kinds == ["mavsdk_not_released"], events
    assert "1 MAVSDK call(s) still running" in events[0][1]
    assert fa._mavsdk is None and fa._pool is None  # closed all the same: close stays idempotent


def test_the_pool_forgets_finished_calls_and_counts_running_ones() -> None:
    pool = CallPool()
    gate = threading.Event()
    try:
        done = pool.submit(lambda: 1)
        assert done.result(5.0) == 1
        running = pool.submit(gate.wait, 5.0)
        assert pool.running() == [running]
        gate.set()
        running.result(5.0)
        assert pool.running() == []
    finally:
        gate.set()
        pool.shutdown(wait=True)


def test_an_envelope_watch_that_fails_takes_the_vehicle_back() -> None:
    class _Offboard:
        async def stop(self) -> None:  # the vehicle acknowledges HOLD
            return None

    def broken(now: float) -> OffboardEnd | None:
        raise RuntimeError("telemetry state corrupt")

    async def main() -> tuple[list[tuple[str, str]], FlightAdapter]:
        events: list[tuple[str, str]] = []
        fa = FlightAdapter(on_event=lambda kind, msg: events.append((kind, msg)))
        fa._loop = asyncio.get_running_loop()
        fa._offboard = _Offboard()
        fa.offboard_engaged = True
        fa._check_envelope = broken  # type: ignore[method-assign]
        watch = asyncio.ensure_future(fa._monitor())
        await asyncio.wait_for(fa.failsafe_done.wait(), 10.0)
        await asyncio.wait_for(watch, 10.0)  # it ended (and did not raise)
        return events, fa

    events, fa = asyncio.run(main())
    assert [k for k, _ in events] == ["monitor_failed", "failsafe", "take_back_ack"], events
    assert "RuntimeError: telemetry state corrupt" in events[0][1]
    assert fa.exit_reason is OffboardEnd.ERROR and not fa.offboard_engaged
