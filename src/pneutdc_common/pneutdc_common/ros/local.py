"""Intra-process delivery between the nodes of one process (``--intra-process``).

rclpy 7.1 has no intra-process transport: two nodes in one process still exchange every
message through the DDS library (serialised, handed to the transport, taken back by the
executor): about 90 us of CPU per message to two subscriptions here, against 15 us
in-process (``benchmarks/bench_local.py``; ``docs/design.md``, finding F9). rclcpp has
``use_intra_process_comms``; this module is pneutdc's counterpart for its own nodes,
switched on per process by
``python -m pneutdc_bringup.compose --intra-process ...`` (:func:`enable`):

* every publisher and subscription of a pneutdc node is still a real DDS endpoint, so the
  ROS graph is unchanged (``ros2 topic info``, the loop nodes' one-publisher check, the
  plant's wait for its subscribers, QoS events);
* a message published on a *carried* topic (durability VOLATILE, one publisher by design:
  every loop topic; not ``/diagnostics``, ``/parameter_events``, ``/rosout``, nor a latched
  topic) goes straight to the same process's subscriptions of that topic and type whose QoS
  DDS would match, as the CDR bytes for a ``raw`` subscription and as a fresh message object
  for any other (never the publisher's own object);
* it goes to DDS as well only while a subscription *outside* the process exists (another
  process or host: the graph is looked up every :data:`REMOTE_REFRESH` s); the process's own
  subscriptions ignore what DDS brings on a topic the process publishes itself, so nothing
  is delivered twice and a foreign publisher of such a topic never reaches the loop (the
  loop nodes' one-publisher check names it and refuses to drive the valve).

Delivery keeps the executor's semantics: a callback never runs inside a publish, nor
inside another callback. A publish queues its deliveries and wakes the executor (a task:
rclpy 7.1's EventsExecutor has no guard conditions); the executor's next turn runs the queue
in order, and what those callbacks publish joins the queue and runs in the same turn: the
whole loop of a sample (the plant's sensor messages, the controllers, the plant's valve
commands) in one turn, without a message through DDS. The recorder's deliveries (a
*background* node) wait until the loop's are done, a few per turn (and never more than
:data:`BACKLOG` behind). At most :data:`TURN` deliveries run in one turn, the rest in the
next, so a lockstep run, whose plant publishes its next sample from the callback of the last
command, never keeps the executor from its timers and services.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
import threading
import time
from typing import Any

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

__all__ = [
    'BACKGROUND_TURN',
    'REMOTE_REFRESH',
    'SHARED_TOPICS',
    'TURN',
    'LocalBus',
    'LocalPublisher',
    'LocalTransport',
    'bus',
    'disable',
    'enable',
    'run_pending',
]

#: Topics with many publishers by design: always over DDS.
SHARED_TOPICS = frozenset({'/diagnostics', '/parameter_events', '/rosout'})
#: Seconds between two looks at whether a carried topic has a subscription outside the process.
REMOTE_REFRESH = 1.0
#: Deliveries of the loop at most in one executor turn; the rest wait for the next turn.
TURN = 500
#: Deliveries to background subscriptions (the recorder's) in one executor turn, at least.
BACKGROUND_TURN = 8
#: Background deliveries waiting at most: a turn runs those beyond it as well, so the
#: recorder never falls behind by more, even when the loop never leaves the CPU (lockstep).
BACKLOG = 2000

_BUS: LocalBus | None = None


def enable() -> LocalBus:
    """Switch intra-process delivery on for the nodes built from now on in this process."""
    global _BUS
    if _BUS is None:
        _BUS = LocalBus()
    return _BUS


def disable() -> None:
    """Switch it off again (for nodes built from now on; a test's clean-up)."""
    global _BUS
    _BUS = None


def bus() -> LocalBus | None:
    """The process's bus, None when intra-process delivery is off (the default)."""
    return _BUS


def run_pending() -> None:
    """Run what is queued for the loop now (a realtime loop, before its next tick).

    Nothing without a bus. The realtime plant calls it before each tick: behind time it
    serves one executor event per tick, and that event need not be the bus's turn; without
    this the next sample's messages would queue in front of the controllers' answers to the
    last one (the compensators would see their demands fall behind the pressures).
    """
    if _BUS is not None:
        _BUS.drain()


def carried(topic: str, qos: QoSProfile) -> bool:
    """Whether a publisher of ``topic`` (fully resolved) with ``qos`` delivers in-process.

    Examples
    --------
    >>> from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS
    >>> carried('/mount_fl/payload/accel', CONTROL_QOS), carried('/tdc/active', LATCHED_QOS)
    (True, False)
    >>> carried('/diagnostics', CONTROL_QOS)
    False
    """
    return topic not in SHARED_TOPICS and qos.durability == DurabilityPolicy.VOLATILE


def compatible(offered: QoSProfile, requested: QoSProfile) -> bool:
    """Whether DDS would match a publisher offering ``offered`` with a ``requested`` reader.

    Only the two policies a pneutdc topic can differ in: reliability and durability.

    Examples
    --------
    >>> from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS
    >>> compatible(CONTROL_QOS, CONTROL_QOS), compatible(CONTROL_QOS, LATCHED_QOS)
    (True, False)
    """
    if (
        offered.reliability == ReliabilityPolicy.BEST_EFFORT
        and requested.reliability == ReliabilityPolicy.RELIABLE
    ):
        return False
    return not (
        offered.durability == DurabilityPolicy.VOLATILE
        and requested.durability == DurabilityPolicy.TRANSIENT_LOCAL
    )


def _run(queue: deque[tuple[Callable[[Any], None], Any]], count: int) -> int:
    for _ in range(count):
        callback, payload = queue.popleft()
        callback(payload)
    return count


class _Endpoint:
    """One in-process subscription: what it wants and where it goes."""

    __slots__ = ('background', 'callback', 'msg_type', 'qos', 'raw')

    def __init__(
        self,
        msg_type: type,
        callback: Callable[[Any], None],
        raw: bool,
        qos: QoSProfile,
        background: bool = False,
    ) -> None:
        self.background = background
        self.msg_type = msg_type
        self.callback = callback
        self.raw = raw
        self.qos = qos


class LocalBus:
    """The process's in-process subscriptions and the queue of what is to be delivered.

    Deliveries run in one thread: the executor's (and the realtime plant's loop, which
    drives it). A publish from another thread is handed over under a lock and delivered on
    the executor's next turn.
    """

    def __init__(self) -> None:
        self._subs: dict[tuple[str, type], list[_Endpoint]] = {}
        #: Changes with every subscription added or removed (publishers cache their targets).
        self.version = 0
        self._count: dict[str, int] = {}
        self._background: deque[tuple[Callable[[Any], None], Any]] = deque()
        self._publishing: dict[tuple[str, type], int] = {}
        self._queue: deque[tuple[Callable[[Any], None], Any]] = deque()
        self._draining = False
        self._thread = threading.get_ident()
        self._executor: Any = None
        self._handover: deque[tuple[_Endpoint, Any]] = deque()
        self._woken = False
        self._lock = threading.Lock()
        #: (namespace, name) of every node of the process that has a subscription.
        self.local_nodes: set[tuple[str, str]] = set()
        #: Messages delivered in-process, and sent to DDS as well (a remote subscription).
        self.delivered = 0
        self.sent_to_dds = 0

    # -- endpoints ------------------------------------------------------------------------
    def add_publisher(self, node: Any, pub: Any) -> LocalPublisher | None:
        """Wrap ``pub`` if its topic is carried (else None: the caller keeps ``pub``)."""
        if not carried(pub.topic_name, pub.qos_profile):
            return None
        key = (pub.topic_name, pub.msg_type)
        self._publishing[key] = self._publishing.get(key, 0) + 1
        return LocalPublisher(self, node, pub)

    def remove_publisher(self, pub: LocalPublisher) -> None:
        """A wrapped publisher is destroyed."""
        key = (pub.topic_name, pub.msg_type)
        self._publishing[key] = max(0, self._publishing.get(key, 0) - 1)

    def add_subscription(
        self,
        node: Any,
        msg_type: type,
        topic: str,
        callback: Callable[[Any], None],
        raw: bool,
        qos: QoSProfile,
        background: bool = False,
    ) -> _Endpoint:
        """Register an in-process subscription (``topic`` fully resolved); returns its handle.

        A ``background`` subscription (the recorder's) is served after the loop's.
        """
        endpoint = _Endpoint(msg_type, callback, raw, qos, background)
        self._subs.setdefault((topic, msg_type), []).append(endpoint)
        self._count[topic] = self._count.get(topic, 0) + 1
        self.version += 1
        self.local_nodes.add((node.get_namespace(), node.get_name()))
        return endpoint

    def remove_subscription(self, topic: str, msg_type: type, endpoint: Any) -> None:
        """An in-process subscription is destroyed: nothing more is delivered to it."""
        subs = self._subs.get((topic, msg_type), [])
        if endpoint in subs:
            subs.remove(endpoint)
            self._count[topic] -= 1
            self.version += 1

    def subscription_count(self, topic: str) -> int:
        """The process's subscriptions of ``topic``, of any type."""
        return self._count.get(topic, 0)

    def subscriptions(self, topic: str, msg_type: type) -> list[_Endpoint]:
        """The in-process subscriptions of ``topic`` and ``msg_type``."""
        return list(self._subs.get((topic, msg_type), ()))

    def publishes(self, topic: str, msg_type: type) -> bool:
        """Whether a node of this process publishes ``topic`` in-process."""
        return self._publishing.get((topic, msg_type), 0) > 0

    # -- delivery -------------------------------------------------------------------------
    def deliver(self, pub: LocalPublisher, msg: Any) -> None:
        """Queue ``msg`` for every matching in-process subscription; wake the executor.

        From a thread other than the bus's, the deliveries are handed over to the executor's
        next turn.
        """
        subs = pub.targets()
        if not subs:
            return
        items = self._payloads(msg, subs)
        if threading.get_ident() != self._thread:
            with self._lock:
                self._handover.extend(items)
            self._wake(pub)
            return
        for sub, payload in items:
            (self._background if sub.background else self._queue).append((sub.callback, payload))
        if not self._draining and not self._woken:
            self._wake(pub)

    def _wake(self, pub: LocalPublisher) -> None:
        # the executor runs the queue on its next turn (rclpy 7.1's EventsExecutor has no
        # guard conditions; a task costs about 1 us here)
        executor = pub.executor
        if executor is not None:
            self._executor = executor
            self._woken = True
            executor.create_task(self.drain)

    def _payloads(self, msg: Any, subs: list[_Endpoint]) -> list[tuple[_Endpoint, Any]]:
        out = []
        raw = bytes(msg) if isinstance(msg, (bytes, bytearray, memoryview)) else None
        for sub in subs:
            if raw is None:
                raw = serialize_message(msg)
            out.append((sub, raw if sub.raw else deserialize_message(raw, sub.msg_type)))
        self.delivered += len(out)
        return out

    def _take_handover(self) -> None:
        """Queue what other threads published (under the lock they handed it over with)."""
        if not self._handover:
            return
        with self._lock:
            for sub, payload in self._handover:
                queue = self._background if sub.background else self._queue
                queue.append((sub.callback, payload))
            self._handover.clear()

    def drain(self) -> None:
        """Run the queue: the loop's deliveries first, then some of the background's.

        At most :data:`TURN` deliveries of the loop and :data:`BACKGROUND_TURN` of the
        background (the recorder) run in one turn, and those of the background beyond
        :data:`BACKLOG`; the rest wait for the next, so the executor's other work (the
        realtime plant's next tick) comes between.
        """
        if self._draining:
            return
        self._draining = True
        self._woken = False
        queue, background = self._queue, self._background
        self._take_handover()
        try:
            for _ in range(TURN):
                if not queue:
                    break
                callback, payload = queue.popleft()
                callback(payload)
            if not queue:
                for _ in range(BACKGROUND_TURN):
                    if queue or not background:
                        break
                    callback, payload = background.popleft()
                    callback(payload)
            while len(background) > BACKLOG:
                callback, payload = background.popleft()
                callback(payload)
        finally:
            self._draining = False
        if (queue or background) and self._executor is not None and not self._woken:
            self._woken = True
            self._executor.create_task(self.drain)

    def finish(self) -> int:
        """Run everything still queued, the background's too; returns the deliveries run.

        For the end of the process: before the recorder closes its bag, what was published
        reaches it.
        """
        self._take_handover()
        ran = 0
        queue, background = self._queue, self._background
        self._draining = True  # no wake-up tasks: this runs the queues
        try:
            # the background's, then the loop's queued so far (not what those callbacks
            # publish in turn: a lockstep chain would never end), then the background's again
            ran += _run(background, len(background))
            ran += _run(queue, len(queue))
            ran += _run(background, len(background))
        finally:
            self._draining = False
        return ran


class LocalPublisher:
    """A DDS publisher whose messages also go straight to the process's own subscriptions.

    Everything but :meth:`publish` is the wrapped rclpy publisher's (``topic_name``,
    ``qos_profile``, ``wait_for_all_acked``, ...).
    """

    def __init__(self, local: LocalBus, node: Any, pub: Any) -> None:
        self._bus = local
        self._node = node
        self.publisher = pub
        self.topic_name: str = pub.topic_name
        self.msg_type: type = pub.msg_type
        self.qos_profile: QoSProfile = pub.qos_profile
        self._remote = False
        self._next_look = 0.0
        self._targets: list[_Endpoint] = []
        self._version = -1

    def __getattr__(self, name: str) -> Any:
        return getattr(self.publisher, name)

    def targets(self) -> list[_Endpoint]:
        """The process's subscriptions this publisher delivers to (QoS DDS would match)."""
        local = self._bus
        if self._version != local.version:
            self._version = local.version
            self._targets = [
                sub
                for sub in local.subscriptions(self.topic_name, self.msg_type)
                if compatible(self.qos_profile, sub.qos)
            ]
        return self._targets

    @property
    def executor(self) -> Any:
        """The executor of the publishing node (None before it is added to one)."""
        return self._node.executor

    def remote(self) -> bool:
        """Whether a subscription outside this process exists (looked up every second)."""
        now = time.monotonic()
        if now >= self._next_look:
            self._next_look = now + REMOTE_REFRESH
            # every subscription of the process's nodes is on the bus (whatever its type)
            here = self._bus.subscription_count(self.topic_name)
            self._remote = self._node.count_subscribers(self.topic_name) > here
        return self._remote

    def publish(self, msg: Any) -> None:
        """Deliver in-process, and over DDS while a subscription outside the process exists."""
        self._bus.deliver(self, msg)
        if self.remote():
            self.publisher.publish(msg)
            self._bus.sent_to_dds += 1


class LocalTransport:
    """Mixin of the pneutdc node classes: their publishers and subscriptions use the bus.

    With no bus (:func:`enable` not called) it adds nothing: ``create_publisher`` and
    ``create_subscription`` are rclpy's. A node class with ``local_background = True`` (the
    recorder) has its in-process deliveries served after the loop's.
    """

    #: Serve this node's in-process deliveries after the loop's (the recorder).
    local_background = False

    def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any, **kwargs: Any) -> Any:
        """Rclpy's ``create_publisher``; on a carried topic, wrapped in a LocalPublisher."""
        pub = super().create_publisher(msg_type, topic, qos_profile, **kwargs)  # type: ignore[misc]
        local = _BUS
        if local is None:
            return pub
        return local.add_publisher(self, pub) or pub

    def create_subscription(
        self,
        msg_type: Any,
        topic: str,
        callback: Callable[[Any], None],
        qos_profile: Any,
        **kwargs: Any,
    ) -> Any:
        """Rclpy's ``create_subscription``; also registered on the bus when there is one."""
        local = _BUS
        if local is None:
            return super().create_subscription(  # type: ignore[misc]
                msg_type, topic, callback, qos_profile, **kwargs
            )
        resolved: list[str] = []

        def from_dds(msg: Any) -> None:
            # what DDS brings on a topic the process publishes itself is a copy of what was
            # delivered in-process, or a foreign publisher's
            if not local.publishes(resolved[0], msg_type):
                callback(msg)

        sub = super().create_subscription(  # type: ignore[misc]
            msg_type, topic, from_dds, qos_profile, **kwargs
        )
        resolved.append(sub.topic_name)
        endpoint = local.add_subscription(
            self,
            msg_type,
            sub.topic_name,
            callback,
            bool(kwargs.get('raw', False)),
            sub.qos_profile,
            bool(getattr(self, 'local_background', False)),
        )
        self._local_endpoints = getattr(self, '_local_endpoints', {})
        self._local_endpoints[id(sub)] = (local, sub.topic_name, msg_type, endpoint)
        return sub

    def destroy_subscription(self, subscription: Any) -> Any:
        """Rclpy's ``destroy_subscription``; its in-process delivery ends too."""
        entry = getattr(self, '_local_endpoints', {}).pop(id(subscription), None)
        if entry is not None:
            entry[0].remove_subscription(*entry[1:])
        return super().destroy_subscription(subscription)  # type: ignore[misc]

    def destroy_publisher(self, publisher: Any) -> Any:
        """Rclpy's ``destroy_publisher``, for a wrapped publisher too."""
        if isinstance(publisher, LocalPublisher):
            publisher._bus.remove_publisher(publisher)
            publisher = publisher.publisher
        return super().destroy_publisher(publisher)  # type: ignore[misc]
