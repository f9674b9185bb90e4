"""ROS 2 plumbing shared by the pneutdc nodes: parameters, QoS, stamps, messages, spinning.

This is the only place the node shells get rclpy behaviour from, so every node declares its
parameters, validates live changes, stamps samples and shuts down the same way:

* :func:`declare` turns :class:`~pneutdc_plant.paramspec.ParamSpec` declarations into ROS 2
  parameters with ``ParameterDescriptor`` (description, unit, range, read-only); an
  out-of-range value at start-up raises :class:`~pneutdc_plant.errors.ParameterError` naming
  the parameter, value and range;
* :class:`LiveParameters` validates a live ``ros2 param set`` against the declaration *and*
  the node's frozen config (cross-parameter rules such as 0 < b < 2 m/Ap), answering with a
  reason, and hands the accepted config to the node;
* :data:`CONTROL_QOS` (reliable, keep last 50, volatile) for the 1 kHz loop topics and
  :data:`LATCHED_QOS` (transient local) for state topics;
* :func:`run` creates one executor per process and spins it until Ctrl-C / SIGTERM /
  ``rclpy.shutdown``, then destroys the nodes cleanly.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
import gc
import os
import sys
import time
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import FluidPressure, Imu, JointState

from pneutdc_plant.cdr import ImuCodec, PressureCodec
from pneutdc_plant.errors import ConfigurationError, ParameterError, PneutdcError
from pneutdc_plant.paramspec import ParamSpec

__all__ = [
    'CONTROL_QOS',
    'LATCHED_QOS',
    'Diagnostics',
    'LiveParameters',
    'SensorPublishers',
    'declare',
    'fluid_pressure',
    'imu',
    'make_executor',
    'named_values',
    'ns_from_stamp',
    'read_named',
    'run',
    'stamp_from_ns',
]

#: QoS of the 1 kHz control-loop topics: reliable (a lock-step run must not lose a sample),
#: keep last 5000 (five seconds: a subscriber such as the recorder may fall that far behind,
#: e.g. through a pause of the machine, without loss), volatile.
CONTROL_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=5000,
    durability=DurabilityPolicy.VOLATILE,
)
#: QoS of state topics (e.g. tdc/active): the last value reaches late subscribers.
LATCHED_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

_NS = 1_000_000_000


def stamp_from_ns(t_ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds."""
    return Time(sec=int(t_ns // _NS), nanosec=int(t_ns % _NS))


def ns_from_stamp(stamp: Time) -> int:
    """Integer nanoseconds from builtin_interfaces/Time."""
    return stamp.sec * _NS + stamp.nanosec


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    unit = f' [{spec.unit}]' if spec.unit else ''
    desc = ParameterDescriptor(description=f'{spec.description}{unit}', read_only=spec.read_only)
    if spec.choices:
        desc.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    elif spec.kind is float and (spec.low is not None or spec.high is not None):
        desc.floating_point_range = [
            FloatingPointRange(
                from_value=float(spec.low if spec.low is not None else -sys.float_info.max),
                to_value=float(spec.high if spec.high is not None else sys.float_info.max),
                step=0.0,
            )
        ]
    elif spec.kind is int and (spec.low is not None or spec.high is not None):
        desc.integer_range = [
            IntegerRange(
                from_value=int(spec.low if spec.low is not None else -(2**63)),
                to_value=int(spec.high if spec.high is not None else 2**63 - 1),
                step=1,
            )
        ]
    return desc


def declare(node: Node, specs: Sequence[ParamSpec]) -> dict[str, Any]:
    """Declare ``specs`` on ``node``; return their validated values.

    Raises
    ------
    ParameterError
        For a value (from a parameter file or ``-p``) outside its range or of the wrong
        type, naming the node, the parameter and the value.
    """
    values: dict[str, Any] = {}
    for spec in specs:
        try:
            param = node.declare_parameter(spec.name, spec.default, _descriptor(spec))
        except ParameterException as exc:
            raise ParameterError(f'{node.get_name()}: parameter {spec.name!r}: {exc}') from None
        try:
            values[spec.name] = spec.validate(param.value)
        except ParameterError as exc:
            raise ParameterError(f'{node.get_name()}: {exc}') from None
    _check_unknown(node, specs)
    return values


#: Parameters a node may be given without declaring them: rclpy's own, and the shared
#: ``/**`` section of config/pneutdc.yaml that every node of the graph receives.
_ALWAYS_ALLOWED = (
    'use_sim_time',
    'start_type_description_service',
    'sample_rate',
    'static_pressure',
)


def _check_unknown(node: Node, specs: Sequence[ParamSpec]) -> None:
    """Refuse parameters given to the node (file or ``-p``) that it does not declare.

    ROS 2 silently ignores them, so a misspelt ``gian: 20000`` would leave the default gain
    in place; pneutdc names the key, the node and the closest declared names instead.
    """
    import difflib

    declared = {s.name for s in specs}
    given = getattr(node, '_parameter_overrides', {}) or {}
    for key in given:
        if key in declared or key in _ALWAYS_ALLOWED or key.startswith('qos_overrides.'):
            continue
        close = difflib.get_close_matches(key, sorted(declared), n=3)
        hint = f'; did you mean {", ".join(close)}?' if close else ''
        raise ConfigurationError(
            f'{node.get_name()}: unknown parameter {key!r}{hint} '
            f'(declared: {", ".join(sorted(declared))})'
        )


class LiveParameters:
    """Validate and apply live parameter changes against the declarations and a config.

    Parameters
    ----------
    node : Node
        The node whose parameters are watched.
    specs : sequence of ParamSpec
        Declarations (types, ranges, read-only).
    values : dict
        Current values (updated in place when a change is accepted).
    build : callable
        ``build(values) -> config``; raises ParameterError for a combination that is not
        allowed. Its message becomes the ``reason`` the caller of ``ros2 param set`` sees.
    apply : callable
        ``apply(config)`` called with the new config once a change is accepted.
    """

    def __init__(
        self,
        node: Node,
        specs: Sequence[ParamSpec],
        values: dict[str, Any],
        build: Callable[[Mapping[str, Any]], Any],
        apply: Callable[[Any], None],
    ) -> None:
        self._specs = {s.name: s for s in specs}
        self._values = values
        self._build = build
        self._apply = apply
        self._pending: Any = None
        self.rejected = 0
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._commit)

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        trial = dict(self._values)
        try:
            for p in params:
                spec = self._specs.get(p.name)
                if spec is None:
                    continue  # e.g. use_sim_time: rclpy's own
                trial[p.name] = spec.validate(p.value)
            config = self._build(trial)
        except (ParameterError, PneutdcError, ValueError) as exc:
            self.rejected += 1
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = (trial, config)
        return SetParametersResult(successful=True)

    def _commit(self, params: list[Parameter]) -> None:
        if self._pending is None:
            return
        trial, config = self._pending
        self._pending = None
        self._values.update(trial)
        self._apply(config)


def imu(stamp_ns: int, frame_id: str, accel_z: float, variance: float) -> Imu:
    """sensor_msgs/Imu carrying a vertical acceleration only.

    Orientation and angular velocity are not measured (their covariance[0] is -1, as
    sensor_msgs/Imu specifies); x and y acceleration are not measured either (zero, with a
    variance of 1e6 (m/s^2)^2 meaning "unknown").
    """
    msg = Imu()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.orientation_covariance[0] = -1.0
    msg.angular_velocity_covariance[0] = -1.0
    msg.linear_acceleration.z = accel_z
    cov = msg.linear_acceleration_covariance
    cov[0] = cov[4] = 1e6
    cov[8] = variance
    return msg


def fluid_pressure(
    stamp_ns: int, frame_id: str, absolute: float, variance: float
) -> FluidPressure:
    """sensor_msgs/FluidPressure with the *absolute* pressure [Pa] (ROS convention)."""
    msg = FluidPressure()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.fluid_pressure = absolute
    msg.variance = variance
    return msg


class SensorPublishers:
    """The three sensor topics of an isolator, from the plant simulator or the rig bridge.

    ``base/accel``, ``payload/accel`` (sensor_msgs/Imu, vertical axis) and
    ``chamber/pressure`` (sensor_msgs/FluidPressure, absolute), with CONTROL_QOS.

    Messages are serialized by the raw CDR codecs of :mod:`pneutdc_plant.cdr` (the same
    bytes as :func:`imu` and :func:`fluid_pressure`, at half the cost). Frame ids and
    variances come from the node's ``*_frame_id`` and ``*_noise`` parameters.
    """

    def __init__(self, node: Node, values: Mapping[str, Any]) -> None:
        self.base = node.create_publisher(Imu, 'base/accel', CONTROL_QOS)
        self.payload = node.create_publisher(Imu, 'payload/accel', CONTROL_QOS)
        self.pressure = node.create_publisher(FluidPressure, 'chamber/pressure', CONTROL_QOS)
        self._base = ImuCodec(values['base_frame_id'], values['base_accel_noise'] ** 2)
        self._payload = ImuCodec(values['payload_frame_id'], values['payload_accel_noise'] ** 2)
        self._pressure = PressureCodec(values['chamber_frame_id'], values['pressure_noise'] ** 2)

    @property
    def publishers(self) -> tuple[Any, Any, Any]:
        """(base, payload, pressure) publishers."""
        return self.base, self.payload, self.pressure

    def publish(
        self, stamp_ns: int, base_accel: float, payload_accel: float, chamber_pressure: float
    ) -> None:
        """Publish one sample: accelerations [m/s^2], absolute chamber pressure [Pa].

        The payload and the pressure go first: they are what the control loop waits for.
        """
        self.payload.publish(self._payload.encode(stamp_ns, payload_accel))
        self.pressure.publish(self._pressure.encode(stamp_ns, chamber_pressure))
        self.base.publish(self._base.encode(stamp_ns, base_accel))


def named_values(
    stamp_ns: int, frame_id: str, names: Sequence[str], values: Iterable[float]
) -> JointState:
    """sensor_msgs/JointState used as a stamped vector of named SI values (in ``position``)."""
    msg = JointState()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.name = list(names)
    msg.position = [float(v) for v in values]
    return msg


def read_named(msg: JointState, names: Sequence[str]) -> tuple[float, ...] | None:
    """Values of ``names`` from a named-vector JointState, or None if one is missing."""
    if list(msg.name) == list(names):
        return tuple(msg.position)
    lookup = dict(zip(msg.name, msg.position, strict=False))
    try:
        return tuple(lookup[n] for n in names)
    except KeyError:
        return None


class Diagnostics:
    """Build the node's diagnostic_msgs/DiagnosticArray on /diagnostics."""

    OK = DiagnosticStatus.OK
    WARN = DiagnosticStatus.WARN
    ERROR = DiagnosticStatus.ERROR

    def __init__(self, node: Node, hardware_id: str = 'pneutdc') -> None:
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._hardware_id = hardware_id

    def publish(self, statuses: Iterable[tuple[int, str, str, Mapping[str, Any]]]) -> None:
        """Publish (level, name, message, values) statuses."""
        arr = DiagnosticArray()
        arr.header.stamp = self._node.get_clock().now().to_msg()
        for level, name, message, values in statuses:
            st = DiagnosticStatus()
            st.level = bytes([level]) if isinstance(level, int) else level
            st.name = f'{self._node.get_fully_qualified_name()}: {name}'
            st.message = message
            st.hardware_id = self._hardware_id
            st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
            arr.status.append(st)
        self._pub.publish(arr)


def make_executor(kind: str | None = None) -> Any:
    """One executor for the process: 'events' (default) or 'single'.

    ``PNEUTDC_EXECUTOR`` overrides the default. The EventsExecutor costs about a third of the
    CPU per message of the SingleThreadedExecutor (README, benchmarks).
    """
    kind = kind or os.environ.get('PNEUTDC_EXECUTOR', 'events')
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    if kind == 'single':
        return SingleThreadedExecutor()
    raise ParameterError(f'executor must be events or single, got {kind!r}')


def spin(executor: Any, nodes: Sequence[Node] = (), drain: float = 1.0) -> None:
    """Spin until shutdown, or until a node sets its ``done`` attribute.

    ``EventsExecutor.spin()`` of the rclpy 7.1.6 wheels dispatches one callback and then
    blocks (measured here), so both executors are driven by ``spin_once`` on the same,
    persistent executor (which is what ``spin`` does internally). When several nodes share
    the executor, it keeps spinning ``drain`` seconds after the first is done so the others
    (the recorder) handle the last messages.
    """
    deadline = None
    guard = SpinGuard()
    while rclpy.ok():
        if deadline is None and any(getattr(n, 'done', False) for n in nodes):
            if len(nodes) == 1:
                return
            deadline = time.monotonic() + drain
        if deadline is not None and time.monotonic() > deadline:
            return
        t0 = time.perf_counter()
        executor.spin_once(timeout_sec=0.1)
        guard.after(time.perf_counter() - t0)


class SpinGuard:
    """Keeps a spin loop from burning a CPU if the executor stops blocking.

    A ``spin_once`` that handles a callback takes tens of microseconds; one that returns in
    a few microseconds again and again did nothing and did not wait. Seen once here with the
    EventsExecutor: under SCHED_FIFO such a loop would starve every other task of its CPU.
    After 200 such returns in a row the loop sleeps 1 ms (counted in :attr:`stalls`).
    """

    def __init__(self, fast: float = 20e-6, run: int = 200) -> None:
        self.fast = fast
        self.run = run
        self._count = 0
        self.stalls = 0

    def after(self, elapsed: float) -> None:
        """Call after each ``spin_once`` with the time it took [s]."""
        if elapsed >= self.fast:
            self._count = 0
            return
        self._count += 1
        if self._count >= self.run:
            self._count = 0
            self.stalls += 1
            time.sleep(0.001)


def run(
    factories: Sequence[Callable[[], Node]],
    args: Sequence[str] | None = None,
    executor: str | None = None,
) -> int:
    """Init rclpy, build the nodes, spin one executor, shut down cleanly; return exit code.

    A configuration error while building a node is printed as one line (no traceback) and
    gives exit code 2. Ctrl-C and SIGTERM end the spin and return 0.
    """
    rclpy.init(args=list(args) if args is not None else sys.argv)
    nodes: list[Node] = []
    code = 0
    try:
        try:
            for factory in factories:
                nodes.append(factory())
        except PneutdcError as exc:
            print(f'error: {exc}', file=sys.stderr, flush=True)
            return 2
        ex = make_executor(executor)
        for node in nodes:
            ex.add_node(node)
        # Everything built so far (the plant's ground record: ~10^6 Python floats in lists)
        # lives for the whole run; keep the cyclic garbage collector from scanning it: its
        # full passes otherwise stall a 1 kHz loop by ~50 ms.
        gc.collect()
        gc.freeze()
        drivers = [n for n in nodes if hasattr(n, 'spin_with')]
        try:
            if drivers:
                drivers[0].spin_with(ex)  # a node with a clock of its own drives the executor
            spin(ex, nodes)  # (after a driver: only the drain of the other nodes)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except RuntimeError:  # rclpy's RCLError
            if rclpy.ok():
                raise
            # Ctrl-C/SIGTERM shut the context down between two calls of a timer or of the
            # realtime loop, so a publish found it invalid: that is the normal end.
    finally:
        for node in nodes:
            close = getattr(node, 'close', None)
            if close is not None:
                try:
                    close()
                except RuntimeError:  # rclpy's RCLError
                    if node.context.ok():
                        raise
                    # Ctrl-C/SIGTERM shut the context down while the node was closing
                    # (e.g. waiting for acknowledgements): nothing is left to send.
            node.destroy_node()
        rclpy.try_shutdown()
    return code
