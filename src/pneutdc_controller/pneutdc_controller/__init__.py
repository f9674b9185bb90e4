"""pneutdc_controller: state estimator and time delay controller (Shin & Kim 2009).

ROS-free cores: :mod:`~pneutdc_common.filters`, :mod:`~pneutdc_controller.estimator`
(Section 3.1, Eq. 12), :mod:`~pneutdc_controller.tdc` (Eqs. 8-10). The nodes
``state_estimator`` and ``tdc_controller`` are thin ROS 2 shells around them.
"""

__version__ = '0.1.0'
