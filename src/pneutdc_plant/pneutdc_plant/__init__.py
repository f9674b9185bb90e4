"""pneutdc_plant: the pneumatic isolator of Shin & Kim (2009) as a simulated plant.

ROS-free core modules (numpy/scipy only): :mod:`~pneutdc_plant.parameters` (Table 1),
:mod:`~pneutdc_plant.isolator` (Eq. 2/3), :mod:`~pneutdc_plant.actuator` (Eq. 14 plus
unmodelled dynamics), :mod:`~pneutdc_plant.sensors`, :mod:`~pneutdc_plant.ground`,
:mod:`~pneutdc_plant.criteria`, :mod:`~pneutdc_plant.plant`. The ROS 2 nodes
(``plant_sim``, ``sensor_bridge``) are thin shells around them.
"""

__version__ = '0.1.0'
