"""The message bus: Zenoh sessions on loopback (or given) endpoints with multicast scouting off, publishers that
stamp ``rmw_zenoh``'s attachment, and subscriptions behind a link model that drops, delays and jitters messages.

Zenoh over TCP never drops a message (a lost packet becomes latency), so the radio between the end caps and the
laptop is modelled here, at the receiving side of every link (:class:`LinkModel`), with its own seeded random
stream. Each subscription counts, per topic and publisher, what it received, what its link dropped, duplicates,
and sequence numbers missing without a drop to explain them.
"""

from __future__ import annotations

import heapq
import json
import os
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from superball.errors import UserError
from superball.extras import require
from superball.runtime.messages import DOMAIN, Topic, attachment, encode, read_attachment, topic_of_key


@dataclass(frozen=True)
class LinkModel:
    """One direction of a radio link, applied by the receiver.

    Attributes:
        loss: probability that a message is lost, each independently, in [0, 1).
        latency: delay added to every message [s].
        jitter: standard deviation of a further half-normal delay [s] (messages may then arrive out of order).
    """

    loss: float = 0.0
    latency: float = 0.0
    jitter: float = 0.0

    def __post_init__(self):
        if not (0.0 <= self.loss < 1.0):
            raise UserError(f"packet loss {self.loss}: allowed 0 <= loss < 1")
        for name in ("latency", "jitter"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 <= v <= 10.0):
                raise UserError(f"link {name} {v} s: allowed 0 .. 10 s")

    @property
    def perfect(self) -> bool:
        return self.loss == 0 and self.latency == 0 and self.jitter == 0


PERFECT = LinkModel()


def session_config(connect: list[str], listen: list[str], mode: str = "peer"):
    """A Zenoh configuration: ``mode`` (peer, router), the endpoints, multicast scouting off (gossip on, so peers
    that connect to one router find each other and link directly, as rmw_zenoh's peers do)."""
    zenoh = require("zenoh", "runtime")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "true")
    return conf


def open_session(connect: list[str], listen: list[str], mode: str = "peer"):
    """Open a Zenoh session; a bad endpoint is a UserError naming it."""
    zenoh = require("zenoh", "runtime")
    try:
        return zenoh.open(session_config(connect, listen, mode))
    except Exception as e:  # noqa: BLE001 - zenoh raises ZError with the endpoint in its text
        raise UserError(f"could not open a Zenoh session (connect {connect}, listen {listen}): {e}") from None


@dataclass
class Received:
    """One delivered message: its topic, CDR bytes, sequence number, source timestamp [ns], publisher id, the time
    it was delivered [s since the epoch] and its latency source -> delivery [s]."""

    topic: Topic
    data: bytes
    seq: int
    source_ns: int
    gid: bytes
    delivered: float
    latency: float


@dataclass
class Flow:
    """What one subscription saw of one publisher on one topic."""

    received: int = 0
    dropped: int = 0
    duplicates: int = 0
    seqs: set = field(default_factory=set)
    dropped_seqs: set = field(default_factory=set)
    latencies: list = field(default_factory=list)

    def summary(self) -> dict:
        """Counts, and the sequence numbers missing between the first and last seen that no drop explains."""
        seen = self.seqs | self.dropped_seqs
        gaps = (max(seen) - min(seen) + 1 - len(seen)) if seen else 0
        lat = np.array(self.latencies) if self.latencies else np.zeros(0)
        sample = lat[np.linspace(0, len(lat) - 1, min(len(lat), 500)).astype(int)] if len(lat) else lat
        return {"received": self.received, "dropped": self.dropped, "duplicates": self.duplicates,
                "unexplained_missing": int(gaps), "first_seq": min(seen) if seen else None,
                "last_seq": max(seen) if seen else None,
                "latency_median_s": float(np.median(lat)) if len(lat) else None,
                "latency_p99_s": float(np.percentile(lat, 99)) if len(lat) else None,
                "latency_sample_ms": np.round(sample * 1e3, 4).tolist()}  # fmt: skip


class Subscription:
    """Messages of one key expression, each passed through the link model of its topic and delivered once its
    delay is over (:meth:`take`)."""

    def __init__(self, node: Node, key: str, link_of, rng: np.random.Generator):
        self.node, self._link_of, self._rng = node, link_of, rng
        self._heap: list = []
        self._lock = threading.Condition()
        self._count = 0
        self._closed = False
        self.flows: dict[tuple[str, str], Flow] = {}
        self.key = key
        self._sub = node.session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample) -> None:
        now = time.time()
        topic = topic_of_key(str(sample.key_expr))
        if topic is None:
            return
        try:
            seq, src, gid = read_attachment(None if sample.attachment is None else sample.attachment.to_bytes())
        except ValueError:
            return  # not a runtime message
        link = self._link_of(topic)
        with self._lock:
            if self._closed:
                return
            flow = self.flows.setdefault((topic.name, gid.hex()), Flow())
            if seq in flow.seqs or seq in flow.dropped_seqs:
                flow.duplicates += 1
                return
            if link is not None and link.loss and self._rng.random() < link.loss:
                flow.dropped += 1
                flow.dropped_seqs.add(seq)
                return
            delay = 0.0 if link is None else link.latency + abs(self._rng.normal(0.0, link.jitter)) * (link.jitter > 0)
            at = max(now, src * 1e-9) + delay if delay else now
            flow.received += 1
            flow.seqs.add(seq)
            flow.latencies.append(at - src * 1e-9)
            self._count += 1
            heapq.heappush(self._heap, (at, self._count, Received(topic, sample.payload.to_bytes(), seq, src, gid,
                                                                 at, at - src * 1e-9)))  # fmt: skip
            self._lock.notify_all()

    def close(self) -> None:
        """Receive nothing more: a message whose callback runs after this is neither counted nor delivered (what
        was received before is still delivered by :meth:`take` once due)."""
        with self._lock:
            self._closed = True
        self._sub.undeclare()

    def take(self, *, everything: bool = False) -> list[Received]:
        """The messages whose delay is over (``everything``: all still held), in the order they are due."""
        now, out = time.time(), []
        with self._lock:
            while self._heap and (everything or self._heap[0][0] <= now):
                out.append(heapq.heappop(self._heap)[2])
        return out

    def summary(self) -> dict:
        with self._lock:
            return {f"{name} [{gid[:8]}]": flow.summary() for (name, gid), flow in sorted(self.flows.items())}


class RawInbox:
    """The latest payload on a key expression without attachment or link model (the plant's wire keys); a reader
    waits for the next one with :meth:`wait`."""

    def __init__(self, node: Node, key: str):
        self._cond = threading.Condition()
        self._data: bytes | None = None
        self.overwritten = 0
        self.key = key
        self._sub = node.session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample) -> None:
        with self._cond:
            if self._data is not None:
                self.overwritten += 1
            self._data = sample.payload.to_bytes()
            self._cond.notify_all()

    def wait(self, timeout: float) -> bytes | None:
        """The newest payload not yet taken, waiting up to ``timeout`` [s] for one; None if none came."""
        with self._cond:
            if self._data is None:
                self._cond.wait(timeout)
            data, self._data = self._data, None
            return data


class Publisher:
    """Publishes messages of one topic with sequence numbers from 1 and this process's publisher id."""

    def __init__(self, node: Node, topic: Topic):
        self.topic, self.node = topic, node
        self.seq = 0
        self._pub = node.session.declare_publisher(topic.key(node.domain))

    def put(self, msg) -> int:
        """Publish ``msg`` (a message of :mod:`superball.runtime.messages`); returns its sequence number."""
        self.seq += 1
        self._pub.put(encode(msg), attachment=attachment(self.seq, time.time_ns(), self.node.gid))
        return self.seq


class Node:
    """One process's view of the bus: a session, its clock (the system clock plus ``clock_offset`` [s], what its
    messages are stamped with), its publishers and subscriptions.

    Args:
        name: the node's name (heartbeats, stats).
        connect / listen: Zenoh endpoints.
        clock_offset: this node's clock error [s].
        seed: seed of the link models' random streams.
    """

    def __init__(self, name: str, connect: list[str], listen: list[str] | None = None, clock_offset: float = 0.0,
                 seed: int = 0, domain: int = DOMAIN):  # fmt: skip
        self.name, self.clock_offset, self.domain = name, float(clock_offset), domain
        self.gid = os.urandom(16)
        self.session = open_session(connect, ["tcp/127.0.0.1:0"] if listen is None else listen)
        self._seq = np.random.SeedSequence([seed, *name.encode()])
        self.subscriptions: list[Subscription] = []
        self.publishers: dict[str, Publisher] = {}

    def now(self) -> float:
        """This node's clock [s since the epoch]."""
        return time.time() + self.clock_offset

    def publisher(self, topic: Topic) -> Publisher:
        if topic.name not in self.publishers:
            self.publishers[topic.name] = Publisher(self, topic)
        return self.publishers[topic.name]

    def subscribe(self, key: Topic | str, link_of=None) -> Subscription:
        """Subscribe to a topic (or a key expression such as ``0/**``); ``link_of(topic)`` gives each message's
        link model (None: delivered at once, nothing dropped)."""
        expr = key.key(self.domain) if isinstance(key, Topic) else key
        rng = np.random.default_rng(self._seq.spawn(1)[0])
        sub = Subscription(self, expr, link_of or (lambda _t: None), rng)
        self.subscriptions.append(sub)
        return sub

    def subscribe_raw(self, key: str) -> RawInbox:
        """The latest payload on ``key`` (no attachment, no link model)."""
        return RawInbox(self, key)

    def stats(self) -> dict:
        """Per subscription and flow: received, dropped, duplicates, unexplained gaps, latency."""
        flows: dict = {}
        for s in self.subscriptions:  # keyed by subscription too: two subscriptions may see the same flow
            flows.update({f"{s.key} :: {name}": f for name, f in s.summary().items()})
        return {"node": self.name, "published": {t: p.seq for t, p in self.publishers.items()}, "flows": flows}

    def close(self) -> None:
        try:
            self.session.close()
        except Exception:  # noqa: BLE001 - closing a session whose peers are gone may raise; nothing to keep
            pass
