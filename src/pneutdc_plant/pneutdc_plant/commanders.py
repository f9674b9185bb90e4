"""The rig side's watch of its valve command topic, for ``plant_sim`` and ``sensor_bridge``.

The rule itself (one commander, or the bias) is :class:`~pneutdc_plant.pacing.SoleCommander`,
ROS-free; this is the ROS side both nodes share: counting the topic's publishers in the ROS
graph, naming them, and saying so in the node's log (design.md, finding F13).
"""

from __future__ import annotations

from rclpy.node import Node
from std_msgs.msg import Float64

from pneutdc_common.ros.inputs import publisher_names
from pneutdc_common.ros.local import bus
from pneutdc_plant.pacing import SoleCommander

__all__ = ['CommanderWatch']


class CommanderWatch:
    """The publishers of one valve command topic, checked for the :class:`SoleCommander`.

    The node calls :meth:`check` every ``ERROR_LATENCY`` (0.1 s) and :meth:`on_command` on
    every command before it applies it. Counting costs about 7 us here, so on every command
    it is only counted (named only when more than one).

    One case needs no count per command: when the node's process publishes the topic itself
    with in-process delivery (``--intra-process``: the compensator beside the plant), the
    process's subscriptions ignore what DDS brings on that topic
    (:mod:`pneutdc_common.ros.local`), so a foreign publisher's commands never reach the
    callback; the check every 0.1 s still holds the bias while it publishes.

    Parameters
    ----------
    node : Node
        The rig-side node (its logger says what changed).
    topic : str
        The command topic, fully resolved.
    bias : float
        The valve's bias [V] (or [Pa] with the ideal actuator).
    """

    def __init__(self, node: Node, topic: str, bias: float) -> None:
        self.node = node
        self.topic = topic
        self.sole = SoleCommander(bias)

    def _foreign_commands_dropped(self) -> bool:
        local = bus()
        return local is not None and local.publishes(self.topic, Float64)

    def on_command(self) -> bool:
        """Before a command is applied: count its publishers at once; True on a change."""
        if self.sole.blocked or self._foreign_commands_dropped():
            return False
        if self.node.count_publishers(self.topic) > 1:
            # not only every ERROR_LATENCY: a second commander's first commands would reach
            # the valve before the next check
            return self.check()
        return False

    def check(self) -> bool:
        """Count the topic's publishers (name them if more than one); True on a change.

        A change is a second publisher, one left again, or their names (DDS may know an
        endpoint before the name of its node): each is logged, an ERROR while blocked.
        """
        node, topic = self.node, self.topic
        n = node.count_publishers(topic)
        names = publisher_names(node, [topic]) if n > 1 else []
        sole = self.sole
        was, named = sole.blocked, sole.names
        sole.publishers(n, names)
        if sole.blocked and sole.names != named:
            node.get_logger().error(str(sole.message(topic)))
        elif was and not sole.blocked:
            node.get_logger().warning(
                f'{topic}: {n} publisher(s) now: the valve follows the commands again (a chain '
                'that tripped on the second publisher stays at bias until re-armed)'
            )
        return sole.blocked != was or sole.names != named
