"""Replay a bag: republish the recorded raw CDR bytes with their original QoS and timing."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable

from rclpy.qos import DurabilityPolicy

from .qos import replay_qos
from .reader import Bag, BagError
from .schema import UnknownTypeError, message_class


class BagReplayer:
    """Publishes a bag's messages from a background thread, paced by their receive times.

    ``rate`` scales the playback speed (2.0: twice as fast), ``start_offset`` [s] skips the bag's
    first seconds, ``topics`` restricts playback (None: all), ``loop`` repeats until :meth:`stop`.
    Before sending, it waits up to ``wait_for_subscribers`` seconds until every volatile topic
    has a subscriber (transient-local topics keep their messages for late subscribers anyway).
    """

    def __init__(self, node, bag, *, rate: float = 1.0, start_offset: float = 0.0,
                 topics: Iterable[str] | None = None, loop: bool = False,
                 wait_for_subscribers: float = 5.0):
        if rate <= 0:
            raise BagError(f"rate must be positive, not {rate}")
        if start_offset < 0:
            raise BagError(f"start_offset must be >= 0, not {start_offset}")
        self.node = node
        self.bag = bag if isinstance(bag, Bag) else Bag(bag)
        self.rate = rate
        self.start_offset_ns = int(start_offset * 1e9)
        self.loop = loop
        self.wait_timeout = wait_for_subscribers
        self.topics = self._select_topics(topics)
        self.publishers = {name: self._make_publisher(name) for name in self.topics}
        self.published = 0
        self.error: str | None = None
        self.done = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _select_topics(self, topics) -> list[str]:
        with_messages = [n for n, t in self.bag.topics.items() if t.message_count > 0]
        if not with_messages:
            raise BagError(f"{self.bag.path}: the bag holds no messages")
        if not topics:
            return with_messages
        wanted = [_absolute(t) for t in topics]
        unknown = [t for t in wanted if t not in with_messages]
        if unknown:
            raise BagError(f"{self.bag.path}: no messages on {', '.join(unknown)} "
                           f"(the bag has {', '.join(with_messages)})")
        return wanted

    def _make_publisher(self, topic: str):
        info = self.bag.topics[topic]
        try:
            msg_type = message_class(info.type)
        except UnknownTypeError as exc:
            raise BagError(f"topic {topic}: {exc}") from None
        return self.node.create_publisher(msg_type, topic, replay_qos(info.offered_qos_profiles))

    def wait_for_subscribers(self) -> list[str]:
        """Wait (bounded) for subscribers of the volatile topics; returns those still without."""
        volatile = [p for p in self.publishers.values()
                    if p.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL]
        deadline = time.monotonic() + self.wait_timeout
        waiting = volatile
        while waiting and time.monotonic() < deadline and not self._stop.is_set():
            waiting = [p for p in waiting if p.get_subscription_count() == 0]
            self._stop.wait(0.01)
        return [p.topic_name for p in waiting]

    def play_once(self) -> int:
        """Publish the selected messages once, in log-time order, paced; returns their number."""
        count = 0
        t0_bag = None
        t0_wall = time.monotonic()
        for message in self.bag.messages(self.topics):
            if t0_bag is None:
                t0_bag = message.log_time + self.start_offset_ns
            if message.log_time < t0_bag:
                continue
            delay = t0_wall + (message.log_time - t0_bag) / 1e9 / self.rate - time.monotonic()
            if delay > 0 and self._stop.wait(delay):
                break
            self.publishers[message.topic].publish(message.data)
            count += 1
        self.published += count
        return count

    def run(self) -> None:
        """Wait for subscribers, then play (repeatedly when looping) until done or stopped."""
        log = self.node.get_logger()
        try:
            missing = self.wait_for_subscribers()
            if missing:
                log.warning(f"no subscriber after {self.wait_timeout:g} s on {', '.join(missing)}"
                            "; publishing anyway")
            log.info(f"replaying {self.bag.path}: {len(self.topics)} topics at rate {self.rate:g}")
            while not self._stop.is_set():
                count = self.play_once()
                log.info(f"replayed {count} messages")
                if not self.loop or count == 0:
                    break
        except BagError as exc:
            self.error = str(exc)
            log.error(self.error)
        finally:
            self.done.set()

    def start(self) -> None:
        """Run :meth:`run` in a background thread (the caller keeps spinning its executor)."""
        self._thread = threading.Thread(target=self.run, name="bag_replay", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop playback and wait for the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)


def _absolute(topic: str) -> str:
    return topic if topic.startswith("/") else "/" + topic
