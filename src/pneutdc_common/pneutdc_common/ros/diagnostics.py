"""The node's status on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from pneutdc_common import topics

__all__ = ['Diagnostics']


class Diagnostics:
    """Build the node's diagnostic_msgs/DiagnosticArray on /diagnostics."""

    OK = DiagnosticStatus.OK
    WARN = DiagnosticStatus.WARN
    ERROR = DiagnosticStatus.ERROR

    def __init__(self, node: Node, hardware_id: str = 'pneutdc') -> None:
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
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
