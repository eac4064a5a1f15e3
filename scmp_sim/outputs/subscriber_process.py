"""An event-bus subscriber run in a child process, so that an expensive output works beside the flight.

Why: the run video's chase view is most of the main job's work (BENCHMARKS.md "The main job":
22 of its 37 s of mission on the Xeon) and nothing in the flight waits for it. A
:class:`SubscriberProcess` is subscribed like any output; it hands every event to a child
process (a :class:`multiprocessing.Queue`: its feeder thread pickles, so ``on_event`` does not
wait for the child), where ``factory()`` built the real subscriber, which receives the events
in order. :meth:`SubscriberProcess.close` waits until the child has handled every event and
closed its subscriber (the video file finished), and raises there what the child's subscriber
raised, as one line (the bus then records it, as it records a failing subscriber).

``factory`` must be picklable (a module-level function, or a :func:`functools.partial` of one):
the child is spawned, not forked (the parent's numba and OpenMP threads, PyBullet's clients).
The child sizes its thread pools to one core (:func:`scmp_sim.threads.apply`).

Imports: the standard library, :mod:`scmp_sim.threads`.
"""

from __future__ import annotations

import multiprocessing
import queue
import time
from collections.abc import Callable

from scmp_sim import threads

#: Seconds to wait for the child to finish the events it still holds at close; past it the
#: child is stopped and close says so (a video that long in the making is stuck).
CLOSE_TIMEOUT_S = 600.0


def _serve(events, replies, factory: Callable[[], object]) -> None:
    """The child: build the subscriber, feed it every event until ``None``, close it, reply."""
    threads.apply(1)
    # the child is daemonic (it goes with the parent, whatever ends that), which multiprocessing
    # takes to forbid children of its own; a subscriber may need one (the run video's chase view
    # shares its frames' rows with a render helper, itself daemonic: it goes with this child)
    multiprocessing.current_process().daemon = False
    errors: list[str] = []
    try:
        sub = factory()
    except Exception as e:
        replies.put(("failed", f"{type(e).__name__}: {e}"))
        return
    replies.put(("ready", ""))
    fn = sub if callable(sub) and not hasattr(sub, "on_event") else sub.on_event
    while True:
        ev = events.get()
        if ev is None:
            break
        if errors:
            continue                           # a failed subscriber gets no more events
        try:
            fn(ev)
        except Exception as e:
            errors.append(f"{type(e).__name__}: {e}")
    close = getattr(sub, "close", None)
    if callable(close):
        try:
            close()
        except Exception as e:
            errors.append(f"close: {type(e).__name__}: {e}")
    replies.put(("closed", "; ".join(errors)))


class SubscriberProcess:
    """``factory()`` (run in a child process) builds the subscriber; this object is what the bus
    holds. ``name``: for messages."""

    def __init__(self, factory: Callable[[], object], name: str = "subscriber") -> None:
        ctx = multiprocessing.get_context("spawn")
        self.name = name
        self._events = ctx.Queue()
        self._replies = ctx.Queue()
        self._proc = ctx.Process(target=_serve, args=(self._events, self._replies, factory), daemon=True,
                                 name=f"scmp-{name}")
        self._proc.start()
        self.events_sent = 0
        self._closed = False

    def on_event(self, event) -> None:
        self._events.put(event)
        self.events_sent += 1

    def close(self) -> None:
        """Wait for the child to handle every event and close its subscriber; a failure there
        (or a child that died or hung) is raised as one RuntimeError line."""
        if self._closed:
            return
        self._closed = True
        self._events.put(None)
        problem = ""
        deadline = time.monotonic() + CLOSE_TIMEOUT_S
        try:
            while True:
                try:
                    kind, detail = self._replies.get(timeout=1.0)
                except queue.Empty:
                    if not self._proc.is_alive():
                        problem = f"its process ended (exit code {self._proc.exitcode}) before it finished"
                        break
                    if time.monotonic() > deadline:
                        problem = f"did not finish within {CLOSE_TIMEOUT_S:g} s"
                        break
                    continue
                if kind == "failed":
                    problem = f"could not start: {detail}"
                    break
                if kind == "closed":
                    problem = detail
                    break
        finally:
            if problem:
                # the child may have left events unread: do not wait at exit to flush them into it
                self._events.cancel_join_thread()
            self._proc.join(timeout=10.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(timeout=5.0)
            self._events.close()
            self._replies.close()
        if problem:
            raise RuntimeError(f"{self.name} (in its own process): {problem}")
