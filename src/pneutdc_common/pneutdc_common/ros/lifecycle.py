"""The loop nodes as ROS 2 managed (lifecycle) nodes.

``state_estimator``, ``tdc_controller`` and ``actuator_compensator`` are rclpy lifecycle
nodes, so a lab's lifecycle manager, its launch file or ``pneutdc-launch`` brings the chain
up in the order its drivers come up, through the standard ``~/change_state`` and
``~/get_state`` services:

``unconfigured``
    Parameters declared and validated (a bad value ends the process with one line, exit 2).
``inactive`` (after *configure*)
    The configuration is built, the inputs are subscribed and watched (publishers, QoS,
    conventions), but nothing drives the valve: the estimator and the TDC publish nothing,
    the compensator answers every pressure sample with the bias voltage.
``active`` (after *activate*)
    The node does its job. Activation fails, with the reason on ``/diagnostics`` and in the
    log, while an input has a problem (:meth:`LoopNode.activation_problems`): no publisher,
    more than one, incompatible QoS, no message within ``input_timeout`` (unless
    ``activation_requires_input`` is false: a lockstep plant starts only once the chain is
    active, so nothing can flow before).

With ``autostart`` (the default, so ``ros2 run`` of a node alone works) the node configures
itself at start and activates itself as soon as its inputs allow, once: after that, only an
explicit transition changes its state, and nothing re-activates by itself.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from pneutdc_common.errors import PneutdcError
from pneutdc_common.paramspec import ParamSpec
from pneutdc_common.ros.local import LocalTransport
from pneutdc_common.ros.parameters import declare
from pneutdc_common.shared import MANAGED_PARAMETERS

__all__ = ['ERROR_LATENCY', 'ActiveWatch', 'LoopNode']

_SUCCESS, _FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
#: Seconds within which a new input error is on /diagnostics (besides the 1 Hz report).
ERROR_LATENCY = 0.1


class LoopNode(LocalTransport, LifecycleNode):
    """Base of the managed loop nodes (a :class:`~pneutdc_common.ros.spin.RunnableNode`).

    Subclasses declare their parameters through this constructor, build their inputs and
    outputs in ``__init__`` and call :meth:`start` at its end; they implement
    :meth:`configure`, :meth:`input_errors`, :meth:`waiting_for`, :meth:`activate`,
    :meth:`deactivate`, :meth:`on_input_errors` and :meth:`report`. They read
    :attr:`state` in their callbacks.

    Parameters
    ----------
    node_name : str
        Name of the node.
    specs : sequence of ParamSpec
        Every parameter of the node, :data:`~pneutdc_common.shared.MANAGED_PARAMETERS`
        among them.
    """

    drives_executor = False

    def __init__(self, node_name: str, specs: Sequence[ParamSpec], **kwargs: Any) -> None:
        missing = {s.name for s in MANAGED_PARAMETERS} - {s.name for s in specs}
        if missing:
            raise TypeError(f'{node_name}: a managed node declares {sorted(missing)}')
        super().__init__(node_name, **kwargs)
        self._guard_change_state()
        self.done = False
        self.values = declare(self, specs)
        #: 'unconfigured', 'inactive' or 'active' (the primary lifecycle states).
        self.state = 'unconfigured'
        #: Why the last activation failed (None after a successful one).
        self.activation_refused: str | None = None
        self._autostart = bool(self.values['autostart'])
        self._configure_error: PneutdcError | None = None
        self._errors_reported: tuple[str, ...] = ()
        self.current_errors: tuple[str, ...] = ()

    def _guard_change_state(self) -> None:
        """A transition that is not valid from the current state answers failure.

        rclpy 7.1's ``~/change_state`` raises RCLError out of the executor for such a
        request (``deactivate`` of an inactive node): any client in the domain could kill the
        node with one call. The service's callback is wrapped (rclpy keeps the service in
        ``_service_change_state``; checked by tests/graph/test_own_driver.py).
        """
        service = getattr(self, '_service_change_state', None)
        if service is None:
            return
        original = service.callback

        def guarded(request: Any, response: Any) -> Any:
            try:
                return original(request, response)
            except RuntimeError as exc:  # RCLError: not a transition of the current state
                self.get_logger().warning(
                    f'refused transition {request.transition.id} '
                    f'{request.transition.label!r} from {self.state}: {exc}'
                )
                response.success = False
                return response

        service.callback = guarded

    # -- what subclasses provide ----------------------------------------------------------
    def configure(self) -> None:
        """Build the configuration; raise PneutdcError (one line) if it cannot be built."""

    def input_errors(self) -> list[str]:
        """What is wrong with the inputs now (ERROR on /diagnostics in every state).

        A publisher with incompatible QoS, more than one publisher, a wrong frame, a wrong
        convention, stamps too far apart: things that do not go away by waiting.
        """
        return []

    def waiting_for(self) -> list[str]:
        """What the node still waits for (no publisher yet, no message, P0 being measured)."""
        return []

    def activation_problems(self) -> list[str]:
        """Why the node cannot be activated now (empty: it can)."""
        return self.input_errors() + self.waiting_for()

    def report(self) -> None:
        """Publish the node's status on /diagnostics.

        Called once a second, and within :data:`ERROR_LATENCY` of a change of
        :meth:`input_errors`.
        """

    def activate(self) -> None:
        """Start doing the node's job."""

    def deactivate(self) -> None:
        """Stop driving anything (back to the passive state)."""

    # -- autostart ------------------------------------------------------------------------
    def start(self) -> None:
        """Call at the end of the subclass constructor: report timers; configure if autostart.

        Raises
        ------
        PneutdcError
            If the configuration cannot be built (the process ends with one line, exit 2).
        """
        self.create_timer(1.0, self.report)
        self.create_timer(ERROR_LATENCY, self._watch_errors)
        if not self._autostart:
            return
        if self.trigger_configure() != _SUCCESS:
            if self._configure_error is not None:
                raise self._configure_error
            raise PneutdcError(f'{self.get_name()}: configuration failed')
        self.create_timer(0.1, self._try_autostart)

    def on_input_errors(self, errors: list[str]) -> None:
        """While active, every :data:`ERROR_LATENCY` that :meth:`input_errors` is not empty.

        The node stops driving the loop here (the TDC trips off, the compensator to bias,
        the estimator withholds its estimate): a second publisher, incompatible QoS, a wrong
        frame or convention must not reach the valve.
        """

    def _watch_errors(self) -> None:
        errors = tuple(self.input_errors()) if self.state != 'unconfigured' else ()
        #: The input errors found at the last check (empty: none).
        self.current_errors = errors
        if errors and self.state == 'active':
            self.on_input_errors(list(errors))
        if errors != self._errors_reported:
            self._errors_reported = errors
            self.report()

    def _try_autostart(self) -> None:
        if not self._autostart or self.state != 'inactive':
            return
        if self.activation_problems():
            return  # the reason is on /diagnostics (activation_refused is set below)
        self.trigger_activate()

    # -- transitions ----------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Build the configuration (the configure transition)."""
        try:
            self.configure()
        except PneutdcError as exc:
            self._configure_error = exc
            self.get_logger().error(f'configuration failed: {exc}')
            return _FAILURE
        self.state = 'inactive'
        return _SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Activate if no input has a problem; else fail with the reason."""
        problems = self.activation_problems()
        if problems:
            self.activation_refused = '; '.join(problems)
            if self.input_errors():  # something is wrong
                self.get_logger().error(
                    f'activation refused: {self.activation_refused}', throttle_duration_sec=5.0
                )
            else:  # still waiting for something that comes by itself
                self.get_logger().info(
                    f'not active yet: {self.activation_refused}', throttle_duration_sec=5.0
                )
            self.report()  # the reason on /diagnostics now, for whoever asked
            return _FAILURE
        self.activation_refused = None
        self.state = 'active'
        self._autostart = False  # activated once: from now on only explicit transitions
        self.activate()
        self.get_logger().info('active')
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop driving the loop (back to inactive)."""
        self._autostart = False
        self.state = 'inactive'
        self.deactivate()
        self.get_logger().info('inactive: not driving the loop')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Back to unconfigured."""
        self._autostart = False
        self.state = 'unconfigured'
        return _SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Finalize; an active node stops driving first."""
        if self.state == 'active':
            self.deactivate()
        self.state = 'finalized'
        return _SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """After a failed transition: stop driving, back to unconfigured."""
        if self.state == 'active':
            self.deactivate()
        self.state = 'unconfigured'
        return _SUCCESS

    def end_of_run(self) -> None:
        """The sample source finished (one process, one executor): deactivate if active."""
        if self.state == 'active':
            self.trigger_deactivate()

    # -- RunnableNode ---------------------------------------------------------------------
    def spin_with(self, executor: Any) -> None:
        """Loop nodes do not drive the executor."""
        raise NotImplementedError(f'{self.get_name()} does not drive an executor')

    def close(self) -> None:
        """Called by :func:`~pneutdc_common.ros.spin.run` before ``destroy_node``."""


class ActiveWatch:
    """Whether some managed nodes are active, asked through their ``~/get_state`` services.

    A lockstep sample source (``plant_sim``) starts only once the chain is active, so that
    the first sample is handled by every node.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that asks.
    names : sequence of str
        The managed nodes (relative names resolve in the asking node's namespace).
    """

    def __init__(self, node: Any, names: Sequence[str]) -> None:
        from lifecycle_msgs.srv import ChangeState, GetState

        self._request = GetState.Request()
        self.states: dict[str, str] = dict.fromkeys(names, 'unknown')
        self._clients = {name: node.create_client(GetState, f'{name}/get_state') for name in names}
        self._change = {
            name: node.create_client(ChangeState, f'{name}/change_state') for name in names
        }
        self._futures: dict[str, Any] = {}
        self._deactivate_queue: list[str] = []

    def deactivate(self, order: Sequence[str] | None = None) -> int:
        """Ask the nodes to deactivate, one after the other; how many will be asked.

        Each request is sent once the previous node has answered (a future's callback: no
        nested spinning), so the order holds: the TDC first, which then stops asking for
        anything, before the compensator it drives (which would otherwise see its valve
        taken away under a running TDC and report it as a trip). :attr:`deactivating` is
        True until the last has answered.

        Parameters
        ----------
        order : sequence of str, optional
            The nodes, in the order to deactivate them (default: as given, last first).
        """
        names = list(order) if order is not None else list(reversed(list(self._change)))
        queue = [n for n in names if n in self._change and self._change[n].service_is_ready()]
        self._deactivate_queue = queue
        self._deactivate_next()
        return len(queue)

    def _deactivate_next(self, _future: Any = None) -> None:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        if not self._deactivate_queue:
            return
        name = self._deactivate_queue.pop(0)
        request = ChangeState.Request()
        request.transition.id = Transition.TRANSITION_DEACTIVATE
        future = self._change[name].call_async(request)
        self._pending = future
        future.add_done_callback(self._deactivate_next)

    @property
    def deactivating(self) -> bool:
        """True while a deactivation asked by :meth:`deactivate` has not been answered."""
        pending = getattr(self, '_pending', None)
        return bool(self._deactivate_queue) or (pending is not None and not pending.done())

    @property
    def all_active(self) -> bool:
        """True once every node answered 'active'."""
        return all(state == 'active' for state in self.states.values())

    def poll(self) -> bool:
        """Ask the nodes that are not known to be active; True when all are."""
        for name, client in self._clients.items():
            if self.states[name] == 'active':
                continue
            future = self._futures.get(name)
            if future is not None and future.done():
                result = future.result()
                self.states[name] = result.current_state.label if result else 'unknown'
                future = self._futures.pop(name)
            if name not in self._futures and client.service_is_ready():
                self._futures[name] = client.call_async(self._request)
        return self.all_active
