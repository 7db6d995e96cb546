"""The live-event hub: a slow reader gets the latest heading, never a backlog; a reader that
stops reading discrete events is dropped; publishing never waits for anyone."""

from __future__ import annotations

import asyncio

from app.broadcast import Hub


def test_slow_reader_gets_latest_heading_and_every_discrete_event_in_order() -> None:
    async def scenario() -> None:
        hub = Hub()
        async with hub.subscribe() as sub:
            for i in range(1000):
                hub.publish("heading", {"i": i})
            hub.publish("proposal", {"id": 1})
            hub.publish("alarm", {"id": 2})
            got = [await sub.__anext__() for _ in range(3)]
            assert got == [("proposal", {"id": 1}), ("alarm", {"id": 2}), ("heading", {"i": 999})]
            assert await sub.next(within_s=0.05) is None  # nothing more: no backlog
        assert hub.clients == 0

    asyncio.run(scenario())


def test_reader_that_lets_the_queue_overflow_is_dropped_others_unaffected() -> None:
    async def scenario() -> None:
        hub = Hub(max_queue=8)
        stuck = hub.subscribe()
        healthy = hub.subscribe()
        received: list[int] = []

        async def read() -> None:
            async for _event, data in healthy:
                received.append(data["id"])
                if data["id"] == 19:
                    return

        reader = asyncio.create_task(read())
        for i in range(20):
            hub.publish("correction", {"id": i})
            await asyncio.sleep(0)  # let the healthy reader run, as the event loop would
        await asyncio.wait_for(reader, 1.0)
        assert received == list(range(20))
        assert stuck.dropped and stuck.closed
        assert hub.dropped_clients == 1
        # the dropped subscription drains what it had, then ends
        drained = [item async for item in stuck]
        assert len(drained) == 8
        healthy.close()

    asyncio.run(scenario())


def test_filter_by_kind_and_close_all_ends_streams() -> None:
    async def scenario() -> None:
        hub = Hub()
        sub = hub.subscribe(kinds=["alarm"])
        hub.publish("heading", {"x": 1})
        hub.publish("alarm", {"id": 7})
        assert await sub.next(within_s=0.5) == ("alarm", {"id": 7})
        waiter = asyncio.create_task(sub.next(within_s=5.0))
        await asyncio.sleep(0.01)
        hub.close_all()
        assert await asyncio.wait_for(waiter, 1.0) is None and sub.closed
        assert hub.clients == 0

    asyncio.run(scenario())
