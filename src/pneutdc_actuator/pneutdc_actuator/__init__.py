"""pneutdc_actuator: compensation of the pneumatic pressure actuator (Section 3.2).

ROS-free core :mod:`~pneutdc_actuator.compensator` (inverse valve model feedforward plus PD
feedback, Eqs. 14-15); the node ``actuator_compensator`` is a thin ROS 2 shell around it.
"""

__version__ = '0.1.0'
