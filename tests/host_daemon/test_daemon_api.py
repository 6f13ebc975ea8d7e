"""The Daemon's small public API for tools (the campaign): background(), spawned_tasks(),
timer_stats(), instead of its private _spawn/_tasks/_timer."""

from __future__ import annotations

import asyncio
from typing import Any

from host_daemon.api import Daemon, fresh_url, load_config


class _Log:
    def __getattr__(self, name: str) -> Any:
        return lambda *a, **k: None


async def test_background_tasks_are_listed_and_cancelled_by_stop() -> None:
    d = Daemon(fresh_url("api"), load_config(), logger=_Log(), clock="telemetry")
    assert d.timer_stats() is None  # not started: no wall-clock timer
    gate = asyncio.Event()
    d.background(gate.wait())
    (task,) = d.spawned_tasks()
    assert not task.done()
    d.spawned_tasks().clear()  # a copy: the daemon's own list is untouched
    assert d.spawned_tasks() == [task]
    await d.stop()
    assert task.cancelled()
    assert d.spawned_tasks() == []  # forgotten once done
