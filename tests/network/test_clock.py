"""The clocks (bitrate_etc.network.clock): virtual time by hand, wall time scaled by S."""

from __future__ import annotations

import asyncio
import time

import pytest

from bitrate_etc.errors import InvalidExperiment
from bitrate_etc.network import Clock, NetworkUsageError, VirtualClock, WallClock


async def step_through(clock: VirtualClock, until: float) -> None:
    """Advance from deadline to deadline up to ``until``, letting woken tasks run."""
    await asyncio.sleep(0)
    while (t := clock.next_deadline()) is not None and t <= until:
        clock.advance_to(t)
        await asyncio.sleep(0)
        await asyncio.sleep(0)


def test_virtual_time_moves_only_forward() -> None:
    c = VirtualClock(1.5)
    assert c.now() == 1.5
    assert c.advance(0.5) == 0 and c.now() == 2.0
    assert c.observe(1.0) == 2.0  # an older stamp does not move the clock
    assert c.observe(3.25) == 3.25
    c.advance_to(3.25)  # standing still is allowed
    with pytest.raises(NetworkUsageError, match=r"`t` = 3.0 is before now = 3.25: a clock only"):
        c.advance_to(3.0)
    with pytest.raises(NetworkUsageError, match="`dt` = -1 must be >= 0"):
        c.advance(-1)
    with pytest.raises(NetworkUsageError, match="`t` = nan is not a finite time"):
        c.observe(float("nan"))
    assert c.to_dict() == {"kind": "virtual"} and isinstance(c, Clock)


def test_virtual_waiters_wake_by_deadline_then_arrival() -> None:
    async def main() -> list[tuple[str, float]]:
        clock = VirtualClock()
        woke: list[tuple[str, float]] = []

        async def waiter(name: str, t: float) -> None:
            woke.append((name, await clock.wait_until(t)))

        tasks = [
            asyncio.create_task(waiter(n, t))
            for n, t in [("c", 2.0), ("a", 1.0), ("b", 2.0), ("d", 5.0)]
        ]
        await asyncio.sleep(0)
        assert clock.pending == 4 and clock.next_deadline() == 1.0
        assert clock.advance_to(1.0) == 1
        await asyncio.sleep(0)
        assert clock.advance_to(3.0) == 2  # c and b, in the order they began waiting
        await asyncio.sleep(0)
        tasks[3].cancel()
        await asyncio.sleep(0)
        assert clock.next_deadline() is None and clock.pending == 0
        assert await clock.wait_until(0.5) == 3.0  # a deadline already past returns at once
        await asyncio.gather(*tasks[:3])
        return woke

    # each waiter returns now() at waking: 'a' exactly on time, 'c' and 'b' 1 s late
    assert asyncio.run(main()) == [("a", 1.0), ("c", 3.0), ("b", 3.0)]


def test_virtual_runs_are_deterministic() -> None:
    async def main() -> list[tuple[float, str]]:
        clock = VirtualClock()
        events: list[tuple[float, str]] = []

        async def periodic(name: str, period: float, count: int) -> None:
            for _ in range(count):
                await clock.sleep(period)
                events.append((clock.now(), name))

        tasks = [
            asyncio.create_task(periodic("sensor", 0.25, 8)),
            asyncio.create_task(periodic("plant", 0.5, 4)),
            asyncio.create_task(periodic("channel", 0.75, 2)),
        ]
        await step_through(clock, 10.0)
        await asyncio.gather(*tasks)
        return events

    first, second = asyncio.run(main()), asyncio.run(main())
    assert first == second
    # at equal times, whoever began waiting first wakes first: the plant's 0.5 deadline was
    # set at 0, the sensor's at 0.25; the channel's 0.75 at 0, the sensor's at 0.5
    assert first[:5] == [
        (0.25, "sensor"),
        (0.5, "plant"),
        (0.5, "sensor"),
        (0.75, "channel"),
        (0.75, "sensor"),
    ]
    assert len(first) == 14


def test_wall_clock_scales_real_time() -> None:
    fake = [100.0]
    c = WallClock(8, t0=2.0, time_fn=lambda: fake[0])
    assert c.epoch == 100.0 and c.now() == 2.0
    fake[0] = 105.0
    assert c.now() == 2.0 + 8 * 5.0  # sim time = t0 + S x elapsed real time
    assert c.real_seconds(40.0) == 5.0
    assert WallClock(2.0, epoch=99.0, time_fn=lambda: fake[0]).now() == 12.0
    assert c.to_dict() == {"kind": "wall", "speed": 8.0, "t0": 2.0}
    for bad in (0, -1.0, float("inf"), True):
        with pytest.raises(InvalidExperiment, match=r"`speed` = .* must be a finite number > 0"):
            WallClock(bad)


def test_wall_clock_waits_and_reports_lateness() -> None:
    async def main() -> tuple[float, float, float]:
        clock = WallClock(speed=50.0)
        start = time.monotonic()  # before the target is read: the wait runs from there on
        target = clock.now() + 1.0  # 1 simulated second = 20 ms of real time
        woke = await clock.wait_until(target)
        return woke, target, time.monotonic() - start

    woke, target, real = asyncio.run(main())
    assert woke >= target  # never early
    assert real >= 1.0 / 50.0
    assert woke - target < 50.0 * 0.5  # late by less than half a real second (loose bound)

    async def sleep_zero() -> float:
        clock = WallClock(speed=4.0)
        t = clock.now()
        return await clock.sleep(0.0) - t

    assert asyncio.run(sleep_zero()) >= 0.0
    with pytest.raises(NetworkUsageError, match=r"`dt` = -0\.5 must be >= 0"):
        asyncio.run(WallClock().sleep(-0.5))
