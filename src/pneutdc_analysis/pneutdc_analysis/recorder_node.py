"""``recorder``: writes the control-loop topics to a rosbag2 bag (thin shell around BagWriter).

Subscribes to every topic of ``topics`` with ``raw=True`` (the CDR bytes go to the bag
untouched, as ``ros2 bag record`` does), stores the QoS the publishers offer and the type
hash of every connection, and flushes every ``flush_period`` so a crash loses at most that
much. SIGINT and SIGTERM close the bag properly. Bag timestamps are receive times; the
analysis aligns samples by their header stamps.

The bag is created when the node starts, after every check (path, free space, message types)
has passed: a start-up error prints one line and exits with status 2 without creating
anything. A recorder stopped before any message arrived leaves a complete bag with its topics
and no messages.
"""

from __future__ import annotations

from collections.abc import Callable
from datetime import datetime
import importlib
from pathlib import Path
import time
from typing import Any

from rclpy.event_handler import SubscriptionEventCallbacks
import rclpy.logging
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from std_msgs.msg import Bool

from pneutdc_analysis.bags import BagWriter, QosSpec, TopicSpec
from pneutdc_analysis.recording import RECORDER_PARAMETERS, parse_topic_list
from pneutdc_common import topics
from pneutdc_common.errors import ConfigurationError
from pneutdc_common.ros.diagnostics import Diagnostics
from pneutdc_common.ros.inputs import policy_name
from pneutdc_common.ros.parameters import check_qos_overrides, declare
from pneutdc_common.ros.qos import CONTROL_QOS, LATCHED_QOS
from pneutdc_common.ros.spin import NodeShell, run

__all__ = ['RecorderNode', 'main']

#: Topics whose publishers the recorder does not wait for before it reports ready.
_OPTIONAL = ('diagnostics', 'active')
#: Seconds "ready" waits after the last subscription matched its publishers [s]. A reader
#: that has matched a writer is not yet known to that writer: the writer learns of it from
#: the reader's own discovery announcement, and until then it sends its samples to nobody
#: (measured here: the first 2 valve commands of a lockstep run missing from the bag when
#: "ready" followed the subscription at once, under load).
READY_SETTLE = 0.5


def _message_class(topic: str, msgtype: str) -> Any:
    pkg, _, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError):
        msg = (
            f'recorder: topic {topic}: message type {msgtype} is not installed (no Python '
            f'package {pkg} with message {name}); nothing was recorded'
        )
        raise ConfigurationError(msg) from None


class RecorderNode(NodeShell):
    """Recorder node; see the module docstring."""

    #: In-process (``--intra-process``), what it records is served after the loop.
    local_background = True

    #: Seconds it goes on recording after a stop signal before it closes the bag: when the
    #: whole graph gets the signal at once (its launcher died), what the others publish as
    #: they stop (the valve's last command, the bias) is still in the bag.
    stop_drain = 0.5

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)
        self.values = declare(self, RECORDER_PARAMETERS)
        v = self.values
        try:
            recorded = parse_topic_list(v['topics'])
        except ValueError as exc:
            raise ConfigurationError(str(exc)) from None
        path = Path(v['path'] or f'runs/bag-{datetime.now():%Y%m%d-%H%M%S}')
        depth = int(v['queue_depth'])
        self.counts: dict[str, int] = {}
        qos_of: dict[str, QoSProfile] = {}
        specs = []
        for name, msgtype in recorded.items():
            latched = name.endswith(topics.TDC_ACTIVE)
            qos_of[name] = QoSProfile(
                reliability=ReliabilityPolicy.RELIABLE,
                history=HistoryPolicy.KEEP_LAST,
                depth=1 if latched else depth,
                durability=(
                    DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE
                ),
            )
            offered = LATCHED_QOS if latched else CONTROL_QOS
            full = self.resolve_topic_name(name)
            specs.append(TopicSpec(full, msgtype, QosSpec.from_profile(offered)))
        # Every check before the bag exists: the message classes of rclpy first (a type rosbags
        # knows may not be installed), then BagWriter checks the path, disk space and types.
        classes = {name: _message_class(name, msgtype) for name, msgtype in recorded.items()}
        self.writer = BagWriter(
            path,
            specs,
            storage=v['storage'],
            flush_period=v['flush_period'],
            min_free_bytes=v['min_free_bytes'],
        )
        # Each topic is subscribed once it has a publisher, with the QoS its publishers offer
        # (reliable if every publisher is, else best effort, as ros2 bag record does), so
        # a best-effort driver is recorded too; qos_overrides.<topic>.subscription.* wins.
        self._waiting: dict[str, tuple[Any, str, QoSProfile]] = {}
        self.subscribed: dict[str, QoSProfile] = {}
        self._recorded_subs: dict[str, Any] = {}
        self._matched_at: float | None = None  # when every wanted topic had matched
        self.incompatible: dict[str, str] = {}
        for name, spec in zip(recorded, specs, strict=True):
            self.counts[spec.name] = 0
            self._waiting[spec.name] = (classes[name], name, qos_of[name])
        self._subscribe_ready()
        check_qos_overrides(self, pending=list(self._waiting))
        self.create_timer(0.1, self._subscribe_ready)
        self.get_logger().info(f'recording {len(specs)} topics to {path} ({v["storage"]})')
        self.diagnostics = Diagnostics(self)
        self.create_timer(1.0, self._publish_diagnostics)
        self.path = path
        # Latched "ready" once every recorded control-loop topic has a publisher, so that the
        # plant (wait_for_recorder) starts only when the first sample will be recorded.
        self._wanted = [s.name for s in specs if s.name.rsplit('/', 1)[-1] not in _OPTIONAL]
        self._ready_pub = self.create_publisher(Bool, topics.RECORDER_READY, LATCHED_QOS)
        self._ready = False
        self._ready_timer = self.create_timer(0.1, self._check_ready)

    def _subscribe_ready(self) -> None:
        for full, (cls, name, qos) in list(self._waiting.items()):
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(full)]
            if not offered:
                continue
            if any(q.reliability == ReliabilityPolicy.BEST_EFFORT for q in offered):
                qos.reliability = ReliabilityPolicy.BEST_EFFORT
            if any(q.durability == DurabilityPolicy.VOLATILE for q in offered):
                qos.durability = DurabilityPolicy.VOLATILE
            events = SubscriptionEventCallbacks(incompatible_qos=self._incompatible_handler(full))
            sub = self.create_subscription(
                cls,
                name,
                self._make_callback(full),
                qos,
                raw=True,
                event_callbacks=events,
                qos_overriding_options=QoSOverridingOptions.with_default_policies(),
            )
            self.subscribed[full] = sub.qos_profile
            self._recorded_subs[full] = sub
            del self._waiting[full]

    def _incompatible_handler(self, topic: str) -> Callable[[Any], None]:
        def handler(info: Any) -> None:
            self.incompatible[topic] = policy_name(info)
            self.get_logger().error(
                f'{topic}: a publisher with incompatible QoS ({self.incompatible[topic]}) is '
                'not recorded',
                throttle_duration_sec=5.0,
            )

        return handler

    def _check_ready(self) -> None:
        if self._ready:
            return
        matched = all(
            t in self._recorded_subs and self._recorded_subs[t].get_publisher_count() > 0
            for t in self._wanted
        )
        if not matched:
            self._matched_at = None
            return
        now = time.monotonic()
        if self._matched_at is None:
            self._matched_at = now
        if now - self._matched_at >= READY_SETTLE:
            self._ready = True
            self._ready_timer.cancel()
            self._ready_pub.publish(Bool(data=True))
            self.get_logger().info('every recorded topic has a publisher: ready')

    def _make_callback(self, topic: str) -> Any:
        write = self.writer.write
        counts = self.counts
        if self.get_parameter('use_sim_time').value:
            clock = self.get_clock()

            def now_ns() -> int:
                return clock.now().nanoseconds
        else:
            # the node's clock is the system clock: read it directly (rclpy's Clock.now builds
            # two objects, a third of the recorder's CPU per message in-process)
            now_ns = time.time_ns

        def callback(raw: bytes) -> None:
            write(topic, now_ns(), raw)
            counts[topic] += 1

        return callback

    def _publish_diagnostics(self) -> None:
        values: dict[str, Any] = {
            'path': str(self.path),
            **{f'messages {k}': n for k, n in self.counts.items()},
            **{f'qos {k}': q.reliability.name.lower() for k, q in self.subscribed.items()},
        }
        level, message = Diagnostics.OK, 'recording'
        silent = [t for t, n in self.counts.items() if t in self.subscribed and n == 0]
        if self.incompatible:
            level = Diagnostics.ERROR
            message = 'not recorded (incompatible QoS): ' + ', '.join(
                f'{t} ({p})' for t, p in sorted(self.incompatible.items())
            )
        elif self._waiting and self._ready:
            level, message = Diagnostics.WARN, 'no publisher yet: ' + ', '.join(self._waiting)
        elif not any(self.counts.values()):
            level, message = Diagnostics.WARN, 'recording, but no message has arrived yet'
        elif silent:
            level, message = Diagnostics.WARN, 'recording; nothing yet on ' + ', '.join(silent)
        self.diagnostics.publish([(level, 'recorder', message, values)])

    def close(self) -> None:
        """Close the bag (called on shutdown, also after SIGINT/SIGTERM)."""
        writer = getattr(self, 'writer', None)
        if writer is not None and not writer.closed:
            writer.close()
            text = f'closed {self.path}: {sum(self.counts.values())} messages'
            if self.context.ok():
                self.get_logger().info(text)
            else:  # after SIGINT/SIGTERM /rosout is gone: a child logger goes to the console only
                rclpy.logging.get_logger(f'{self.get_logger().name}.bag').info(text)


def main(args: list[str] | None = None) -> int:
    """Console script ``recorder``."""
    return run([RecorderNode], args)


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(main())
