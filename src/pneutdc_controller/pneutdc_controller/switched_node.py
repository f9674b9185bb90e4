"""What both controller shells share: TDC switched on and off, and ``tdc/active`` told.

:class:`SwitchedNode` is the part of ``tdc_controller`` (one mount) and ``table_controller``
(the modal table) that is the same: the ``~/enable`` service (on only when
:meth:`SwitchedNode.enable_problems` finds nothing, with the reason otherwise), the
activate/deactivate transitions, and the latched ``tdc/active`` that changes whenever the
core's ``active`` does. The control law and its safety latch stay in the ROS-free cores
(:class:`~pneutdc_controller.tdc.TimeDelayController`,
:class:`~pneutdc_controller.modal.ModalController`); each shell provides its inputs.
"""

from __future__ import annotations

from typing import Any, Protocol

from std_msgs.msg import Bool
from std_srvs.srv import SetBool

from pneutdc_common.ros.lifecycle import LoopNode
from pneutdc_common.safety import SilenceWatchdog

__all__ = ['Switchable', 'SwitchedNode']


class Switchable(Protocol):
    """A controller core that can be switched on and off (the ramp and latch are its own)."""

    @property
    def enabled(self) -> bool:
        """Switched on (ramping on, on, or ramping off)."""

    @property
    def active(self) -> bool:
        """Driving the valve (blend > 0)."""

    @property
    def fault(self) -> str | None:
        """Why the core tripped off last (None: no fault latched)."""

    def enable(self, immediately: bool = False) -> None:
        """Switch on (ramping over the ramp time unless ``immediately``); clears the latch."""

    def disable(self, immediately: bool = False) -> None:
        """Switch off (ramping unless ``immediately``)."""


class SwitchedNode(LoopNode):
    """A :class:`~pneutdc_common.ros.lifecycle.LoopNode` whose core TDC switches on and off.

    Subclasses set :attr:`core`, :attr:`watchdog` and :attr:`pub_active` in their
    constructor, call :meth:`create_enable_service`, and provide :meth:`enable_problems` and
    :meth:`first_sample_pending`.
    """

    #: What the switch is called in answers and logs ('TDC', 'modal TDC').
    LABEL = 'TDC'
    core: Switchable
    watchdog: SilenceWatchdog
    pub_active: Any
    #: When the compensator(s) must drive the valve at the latest (monotonic s; None: not set)
    _engage_by: float | None = None
    _active: bool | None = None

    # -- what subclasses provide ----------------------------------------------------------
    def enable_problems(self) -> str | None:
        """Why TDC cannot be switched on now (None: it can)."""
        raise NotImplementedError

    def first_sample_pending(self) -> bool:
        """No input sample has arrived yet (a cold start: switch on at once, no ramp)."""
        raise NotImplementedError

    # -- the switch -----------------------------------------------------------------------
    def create_enable_service(self) -> None:
        """The ``~/enable`` service (std_srvs/SetBool)."""
        self.create_service(SetBool, '~/enable', self._on_enable)

    def switch_on(self) -> None:
        """Switch the core on (re-arming it after a fault, which is logged)."""
        fault = self.core.fault
        if fault is not None:
            self.get_logger().info(f're-armed after: {fault}')
        self.core.enable()
        self._engage_by = None
        self.watchdog.restart()  # the input gets a fresh timeout

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if request.data:
            refused = self.enable_problems()
            if refused:
                response.success = False
                response.message = f'{self.LABEL} stays off: {refused}'
                self.get_logger().error(response.message)
                return response
            self.switch_on()
        else:
            self.core.disable()
        self.values['enabled'] = bool(request.data)
        response.success = True
        response.message = f'{self.LABEL} ramping {"on" if request.data else "off"}'
        self.get_logger().info(response.message)
        self.publish_active()
        return response

    def publish_active(self) -> None:
        """Publish ``tdc/active`` (latched) when the core's ``active`` has changed."""
        active = self.core.active
        if active != self._active:
            self._active = active
            self.pub_active.publish(Bool(data=active))

    # -- lifecycle ------------------------------------------------------------------------
    def activate(self) -> None:
        """Switch TDC on now if ``enabled`` (at once before the first sample: a cold start)."""
        if self.values['enabled']:
            self.core.enable(immediately=self.first_sample_pending())
            self._engage_by = None
        self.publish_active()

    def deactivate(self) -> None:
        """TDC off at once; the demand goes on with blend 0."""
        self.core.disable(immediately=True)
        self.publish_active()
