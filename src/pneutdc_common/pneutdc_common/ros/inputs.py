"""What a loop node knows about each of its inputs: who publishes it, with which QoS, when.

A node that drives (or feeds) the valve must know that each input comes from exactly one
publisher with a compatible QoS, and that it is flowing. :class:`InputWatch` subscribes to
an input with

* the QoS the node chose, overridable the ROS way (``qos_overrides.<topic>.subscription.*``
  parameters, :class:`rclpy.qos_overriding_options.QoSOverridingOptions`);
* an incompatible-QoS event handler: a publisher whose QoS cannot match is named on
  ``/diagnostics`` (ERROR) instead of silence;

and answers :meth:`InputWatch.problems`: no publisher, more than one (naming their nodes: a
second graph in the domain, or a forger), incompatible QoS, no sample for a while. The
node refuses to activate, and stops driving the valve, while an input has a problem.
"""

from __future__ import annotations

from collections.abc import Callable
import time
from typing import Any

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.qos_overriding_options import QoSOverridingOptions

from pneutdc_common.safety import Clock

__all__ = [
    'OBSERVER_TOPICS',
    'InputWatch',
    'OutputWatch',
    'policy_name',
    'publisher_names',
    'takes_part',
]


def publisher_names(node: Node, topics: list[str] | tuple[str, ...]) -> list[str]:
    """Fully qualified names (``/ns/node``) of the nodes publishing any of ``topics``, sorted.

    A node that publishes several of the topics is named once; publishers whose node is not
    known yet (DDS has found the endpoint before the node's name) are counted as such, last.
    """
    out = set()
    unknown = 0
    for topic in topics:
        for info in node.get_publishers_info_by_topic(topic):
            if info.node_name == UNKNOWN_NODE:
                unknown += 1
            else:
                out.add(f'{info.node_namespace.rstrip("/")}/{info.node_name}')
    named = sorted(out)
    if unknown:
        named.append('a node not named yet' if unknown == 1 else f'{unknown} not named yet')
    return named


#: The name rmw gives an endpoint whose node it does not know yet.
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'

#: Topics a node may publish without taking part in the loop: rclpy's own for every node,
#: the diagnostics, and what a recorder announces (rosbag2's split events, pneutdc's
#: readiness). A subscriber that publishes nothing else only watches: a lab's ``ros2 bag
#: record``, ``ros2 topic echo``, a plotter.
OBSERVER_TOPICS = frozenset(
    {'/rosout', '/parameter_events', '/diagnostics', '/events/write_split', '/recorder/ready'}
)


def takes_part(node: Node, namespace: str, name: str) -> bool:
    """Whether the node ``namespace``/``name`` publishes anything beyond :data:`OBSERVER_TOPICS`.

    False for a node not known (yet, or any more), and for an endpoint whose node DDS has not
    named yet: the caller waits rather than count it.
    """
    if name == UNKNOWN_NODE:
        return False
    try:
        published = node.get_publisher_names_and_types_by_node(name, namespace)
    except Exception:  # (rclpy: NodeNameNonExistentError, the node gone meanwhile)
        return False
    return any(not _observer_topic(topic) for topic, _ in published)


def _observer_topic(topic: str) -> bool:
    """A topic of :data:`OBSERVER_TOPICS`, also under a namespace (``/ns/recorder/ready``)."""
    return topic in OBSERVER_TOPICS or any(topic.endswith(t) for t in OBSERVER_TOPICS)


def policy_name(info: Any) -> str:
    """The QoS policy an incompatible-QoS event names, in words ('RELIABILITY')."""
    kind = getattr(info, 'last_policy_kind', None)
    name = getattr(kind, 'name', None)
    if name is None:
        return str(kind)
    return str(name).removeprefix('RMW_QOS_POLICY_').removesuffix('_QOS_POLICY')


class InputWatch:
    """One input topic of a loop node: its subscription and what is known about it.

    Parameters
    ----------
    node : Node
        The node.
    msg_type : type
        Message class.
    topic : str
        Topic (relative names resolve in the node's namespace).
    callback : callable
        Called with each message (the raw CDR bytes when ``raw``).
    qos : QoSProfile
        Default QoS; the ``qos_overrides`` parameters of the topic can change it.
    raw : bool
        Deliver serialized bytes.
    clock : callable, optional
        Time source [s] for the flowing check (default ``time.monotonic``).
    """

    def __init__(
        self,
        node: Node,
        msg_type: type,
        topic: str,
        callback: Callable[[Any], None],
        qos: QoSProfile,
        raw: bool = True,
        clock: Clock = time.monotonic,
    ) -> None:
        self.node = node
        self.name = topic
        self._clock = clock
        self.incompatible: dict[str, int] = {}
        #: Wall time [s since the epoch] of the first incompatible-QoS event (None: none yet).
        self.incompatible_since: float | None = None
        self.last_arrival: float | None = None
        self.messages = 0
        self.lost = 0
        events = SubscriptionEventCallbacks(
            incompatible_qos=self._on_incompatible, message_lost=self._on_lost
        )
        self._callback = callback
        self.subscription = node.create_subscription(
            msg_type,
            topic,
            self._on_message,
            qos,
            raw=raw,
            event_callbacks=events,
            qos_overriding_options=QoSOverridingOptions.with_default_policies(),
        )
        self.topic = self.subscription.topic_name  # fully resolved

    @property
    def qos(self) -> QoSProfile:
        """The QoS the subscription was created with (overrides applied)."""
        return self.subscription.qos_profile

    def _on_message(self, msg: Any) -> None:
        self.last_arrival = self._clock()
        self.messages += 1
        self._callback(msg)

    def _on_incompatible(self, info: Any) -> None:
        policy = policy_name(info)
        self.incompatible[policy] = int(getattr(info, 'total_count', 1))
        if self.incompatible_since is None:
            self.incompatible_since = time.time()

    def _on_lost(self, info: Any) -> None:
        self.lost = int(getattr(info, 'total_count', self.lost + 1))

    def publishers(self) -> list[str]:
        """Fully qualified names of the nodes publishing this topic."""
        return publisher_names(self.node, [self.topic])

    def silence(self) -> float | None:
        """Seconds since the last message (None before the first)."""
        if self.last_arrival is None:
            return None
        return self._clock() - self.last_arrival

    def errors(self, single: bool = True) -> list[str]:
        """What is wrong with this input's publishers (ERROR in any lifecycle state).

        Parameters
        ----------
        single : bool
            Exactly one publisher is required.
        """
        out = []
        reliability = self.qos.reliability.name.lower()
        for policy, count in sorted(self.incompatible.items()):
            out.append(
                f'{self.topic}: {count} publisher(s) with incompatible QoS ({policy}; this '
                f'subscription is {reliability}, depth {self.qos.depth}): set '
                f'qos_overrides.{self.topic}.subscription.* to match the publisher'
            )
        # counting is a cheap graph query; naming the nodes builds an object per endpoint
        # (a few per cent of a 1 kHz process's CPU at the checks' 10 Hz): only when needed
        pubs = self.publishers() if single and self.node.count_publishers(self.topic) > 1 else []
        if len(pubs) > 1:
            out.append(
                f'{self.topic}: {len(pubs)} publishers ({", ".join(pubs)}); one graph only may '
                'drive the loop: is a second graph or a foreign node in this domain?'
            )
        return out

    def waiting(self, flowing_within: float | None = None) -> list[str]:
        """What this input has not delivered yet (WARN while the node waits for it).

        Parameters
        ----------
        flowing_within : float, optional
            The input must have delivered a message within this many seconds.
        """
        out = []
        if not self.node.count_publishers(self.topic):
            out.append(f'{self.topic}: no publisher')
        if flowing_within is not None:
            silent = self.silence()
            if silent is None:
                out.append(f'{self.topic}: no message yet')
            elif silent > flowing_within:
                out.append(f'{self.topic}: no message for {silent:.2f} s')
        return out

    def problems(self, flowing_within: float | None = None, single: bool = True) -> list[str]:
        """:meth:`errors` and :meth:`waiting` together (an empty list when nothing is wrong)."""
        return self.errors(single) + self.waiting(flowing_within)


class OutputWatch:
    """Incompatible-QoS events of one of the node's publishers (a subscriber that cannot match)."""

    def __init__(self) -> None:
        self.incompatible: dict[str, int] = {}

    def events(self) -> PublisherEventCallbacks:
        """The event callbacks to create the publisher with."""
        return PublisherEventCallbacks(incompatible_qos=self._on_incompatible)

    def _on_incompatible(self, info: Any) -> None:
        self.incompatible[policy_name(info)] = int(getattr(info, 'total_count', 1))

    def problems(self, topic: str, sole: Node | None = None) -> list[str]:
        """Subscribers of ``topic`` that cannot receive from this publisher.

        With ``sole`` (the publishing node), also any other node publishing ``topic`` (a
        resolved name): an output that must have one publisher by design, the valve
        command above all, whose consumer (a lab's valve driver) cannot tell two apart.
        Counted first, named only when there is more than one.
        """
        out = [
            f'{topic}: {n} subscriber(s) with QoS incompatible with this publisher ({policy})'
            for policy, n in sorted(self.incompatible.items())
        ]
        if sole is not None and sole.count_publishers(topic) > 1:
            me = sole.get_fully_qualified_name()
            others = [n for n in publisher_names(sole, [topic]) if n != me]
            if others:
                out.append(
                    f'{topic}: also published by {", ".join(others)} (one publisher by '
                    'design: the valve does not follow this node alone)'
                )
        return out
