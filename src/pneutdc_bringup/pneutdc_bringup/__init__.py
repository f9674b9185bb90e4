"""pneutdc_bringup: start, configure and exercise the pneutdc node graph.

``pneutdc-launch`` (:mod:`~pneutdc_bringup.launcher`), the ROS 2 launch file
``launch/pneutdc.launch.py``, ``pneutdc-demo`` (:mod:`~pneutdc_bringup.demo`), the graph's
parameter file ``config/pneutdc.yaml`` (:mod:`~pneutdc_bringup.graphconfig` renders it), and
tools for a running graph: fault injection (:mod:`~pneutdc_bringup.faults`) and a bounded CPU
load (:mod:`~pneutdc_bringup.stress`).
"""

__version__ = '0.2.0'
