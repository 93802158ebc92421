"""The learner's inbox: a bounded queue between zenoh's threads and the learning loop.

Why bounded and drop-oldest: the actors must never wait for the learner. zenoh's publishers
already drop rather than block (congestion control DROP), but a learner that reads slower than
the actors write would still grow an unbounded list until memory ran out. When the inbox is
full the oldest transition goes (a fresher one is worth more to an off-policy learner) and is
counted as `overflow`.

Loss in transit is counted from the streams themselves: each Transition names its actor, the
actor's incarnation and vector-env row, and its (episode, step). Within a stream the next one
must be step + 1, or step 0 of episode + 1 after a terminal one; anything else is a gap, counted
as the fewest transitions that explain it (`lost` is a lower bound: a lost episode end is one
transition, however long the episode was). A new incarnation of an actor is a rejoin.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field

from navhd.fleet.codec import CodecError, Received, decode_transition
from navhd.fleet.keys import actor_of


@dataclass
class _Stream:
    episode: int
    step: int
    done: bool


@dataclass
class ActorCounts:
    """What the learner received from one actor (over all its incarnations)."""

    received: int = 0
    lost: int = 0
    out_of_order: int = 0
    rejoins: int = 0
    incarnation: str = ""
    streams: dict[int, _Stream] = field(default_factory=dict)

    def as_dict(self) -> dict[str, int | str]:
        return {"received": self.received, "lost": self.lost, "out_of_order": self.out_of_order,
                "rejoins": self.rejoins, "incarnation": self.incarnation}


def gap(last: _Stream, episode: int, step: int) -> int | None:
    """Transitions missing between `last` and (episode, step); None when it goes backwards."""
    if episode == last.episode:
        return step - last.step - 1 if step > last.step else None
    if episode < last.episode:
        return None
    # the rest of the last episode (one at least, unless it ended), whole episodes between
    # (one each at least), then the new episode's first `step` transitions
    return (0 if last.done else 1) + (episode - last.episode - 1) + step


class TransitionInbox:
    """Bounded FIFO of decoded Transitions, fed from any thread.

    Args:
        capacity: transitions held at most; beyond it the oldest are dropped (`overflow`).
    """

    def __init__(self, capacity: int = 50_000) -> None:
        if capacity < 1:
            raise ValueError(f"inbox capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self._queue: deque[Received] = deque(maxlen=capacity)
        self._lock = threading.Lock()
        self.actors: dict[str, ActorCounts] = {}
        self.received = 0
        self.overflow = 0
        self.undecodable = 0

    def on_sample(self, key: str, payload: bytes) -> None:
        """A zenoh sample on navhd/<actor>/transition; never raises, never blocks for long."""
        try:
            actor = actor_of(key)
            row = decode_transition(payload)
        except (CodecError, ValueError):
            with self._lock:
                self.undecodable += 1
            return
        self.put(actor, row)

    def put(self, actor: str, row: Received) -> None:
        with self._lock:
            counts = self.actors.get(actor)
            if counts is None:
                counts = self.actors[actor] = ActorCounts(incarnation=row.incarnation)
            elif row.incarnation != counts.incarnation:
                counts.rejoins += 1
                counts.incarnation = row.incarnation
                counts.streams.clear()
            self._track(counts, row)
            counts.received += 1
            self.received += 1
            if len(self._queue) == self.capacity:
                self.overflow += 1  # deque(maxlen) drops the oldest on append
            self._queue.append(row)

    @staticmethod
    def _track(counts: ActorCounts, row: Received) -> None:
        last = counts.streams.get(row.env)
        done = row.terminated or row.truncated
        if last is None:
            counts.streams[row.env] = _Stream(row.episode, row.step, done)
            return
        missing = gap(last, row.episode, row.step)
        if missing is None:
            counts.out_of_order += 1
            return
        counts.lost += missing
        last.episode, last.step, last.done = row.episode, row.step, done

    def drain(self, most: int | None = None) -> list[Received]:
        """Take up to `most` (all when None) of the queued transitions, oldest first."""
        with self._lock:
            if most is None or most >= len(self._queue):
                rows = list(self._queue)
                self._queue.clear()
                return rows
            return [self._queue.popleft() for _ in range(most)]

    def __len__(self) -> int:
        return len(self._queue)

    def snapshot(self) -> dict:
        with self._lock:
            return {
                "received": self.received, "overflow": self.overflow,
                "undecodable": self.undecodable, "queued": len(self._queue),
                "capacity": self.capacity,
                "lost": sum(a.lost for a in self.actors.values()),
                "actors": {name: a.as_dict() for name, a in sorted(self.actors.items())},
            }
