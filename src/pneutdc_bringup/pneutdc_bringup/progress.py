"""The plant's simulated time, followed from its ``/diagnostics`` (for progress bars)."""

from __future__ import annotations

from collections.abc import Callable
import threading

from pneutdc_common import topics

__all__ = ['PlantClock']


class PlantClock:
    """Follows ``sim_time_s`` of the plant's status on ``/diagnostics``, in a thread.

    Parameters
    ----------
    domain_id : int
        ROS_DOMAIN_ID of the graph.
    name : str
        Name of the listening node.
    on_update : callable, optional
        Called with the simulated time [s] about every 0.2 s (a progress bar's update).
    """

    def __init__(
        self,
        domain_id: int,
        name: str = 'pneutdc_progress',
        on_update: Callable[[float], None] | None = None,
    ) -> None:
        self.sim_time = 0.0
        self._name = name
        self._on_update = on_update
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, args=(domain_id,), daemon=True)
        self._thread.start()

    def _spin(self, domain_id: int) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain_id)
        node = rclpy.create_node(self._name, context=ctx)

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                if st.name.endswith('plant_sim: plant'):
                    for kv in st.values:
                        if kv.key == 'sim_time_s':
                            self.sim_time = float(kv.value)

        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        try:
            while not self._stop.is_set() and ctx.ok():
                ex.spin_once(timeout_sec=0.2)
                if self._on_update is not None:
                    self._on_update(self.sim_time)
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)

    def close(self) -> None:
        """Stop following (waits up to 2 s for the thread)."""
        self._stop.set()
        self._thread.join(timeout=2.0)
