"""An output in its own process (scmp_sim/outputs/subscriber_process.py): every event arrives in
order, close waits for the child's subscriber to finish, and its failures come back as one line."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import pytest

from scmp_sim.mission.events import EventBus
from scmp_sim.mission.replay import grid_events
from scmp_sim.outputs.flightlog import FlightLog, read_log
from scmp_sim.outputs.subscriber_process import SubscriberProcess
from scmp_sim.world.scenario import load_scenario


class _Failing:
    def __init__(self, after: int) -> None:
        self.after = after
        self.n = 0

    def on_event(self, ev) -> None:
        self.n += 1
        if self.n > self.after:
            raise ValueError(f"event {self.n} is one too many")


def _failing(after: int) -> _Failing:
    return _Failing(after)


def _broken() -> None:
    raise OSError("no such device")


def test_a_flight_log_written_in_a_child_process_is_the_same_log(tmp_path):
    sc = load_scenario("random-10")
    events = list(grid_events(sc, "SC-MP"))
    here, there = tmp_path / "here.jsonl", tmp_path / "there.jsonl"
    bus = EventBus()
    bus.subscribe(FlightLog(here))
    sp = SubscriberProcess(functools.partial(FlightLog, there), "flight log")
    bus.subscribe(sp)
    for ev in events:
        bus.publish(ev)
    bus.close()                     # returns once the child's log is closed
    assert bus.errors == [] and sp.events_sent == len(events)
    a, b = read_log(here), read_log(there)
    assert a.bad_lines == b.bad_lines == 0
    assert [json.dumps(r, sort_keys=True) for r in a.records] == [json.dumps(r, sort_keys=True) for r in b.records]


def test_a_failing_child_subscriber_is_reported_in_one_line():
    sc = load_scenario("random-10")
    bus = EventBus()
    bus.subscribe(SubscriberProcess(functools.partial(_failing, 3), "probe"))
    for ev in list(grid_events(sc, "PP"))[:10]:
        bus.publish(ev)
    bus.close()
    assert len(bus.errors) == 1 and "\n" not in bus.errors[0]
    assert "probe (in its own process): ValueError: event 4 is one too many" in bus.errors[0]


def test_a_subscriber_that_cannot_be_built_says_why():
    sp = SubscriberProcess(_broken, "video")
    sp.on_event("anything")
    with pytest.raises(RuntimeError, match=r"video \(in its own process\): could not start: OSError: no such device"):
        sp.close()
    sp.close()                      # a second close does nothing


class _WithHelper:
    """A subscriber with a process of its own (as the run video's chase view has its render helper)."""

    def __init__(self) -> None:
        import multiprocessing
        ctx = multiprocessing.get_context("spawn")
        self.parent, child = ctx.Pipe()
        self.helper = ctx.Process(target=_echo, args=(child,), daemon=True)
        self.helper.start()
        self.seen = []

    def on_event(self, ev) -> None:
        self.parent.send(ev)
        self.seen.append(self.parent.recv())

    def close(self) -> None:
        self.parent.send(None)
        self.helper.join(timeout=10)
        if self.seen != list(range(5)):
            raise ValueError(f"the helper echoed {self.seen}")


def _echo(conn) -> None:
    while (msg := conn.recv()) is not None:
        conn.send(msg)


def test_a_child_subscriber_may_have_a_process_of_its_own():
    sp = SubscriberProcess(_WithHelper, "helper")
    for i in range(5):
        sp.on_event(i)
    sp.close()                      # raises if the helper could not start or echoed wrongly


_UNREAD = """
import sys, time
from scmp_sim.outputs.subscriber_process import SubscriberProcess
from tests.test_subscriber_process import _broken
sp = SubscriberProcess(_broken, "video")
for _ in range(400):
    sp.on_event(b"x" * 100_000)     # 40 MB the child will never read
try:
    sp.close()
except RuntimeError as e:
    print("closed:", e)
"""


def test_a_run_whose_child_subscriber_failed_still_exits():
    # events the failed child never read must not hold the parent at exit (a queue's feeder thread
    # waits to flush them otherwise: the main job once hung there for ten minutes)
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-c", _UNREAD], cwd=root, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-500:]
    assert "closed: video (in its own process): could not start: OSError: no such device" in done.stdout
