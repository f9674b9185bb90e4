"""pneutdc_common: what every pneutdc package and node shares.

ROS-free modules (numpy/scipy only): :mod:`~pneutdc_common.errors`,
:mod:`~pneutdc_common.validation`, :mod:`~pneutdc_common.paramspec` (parameter
declarations), :mod:`~pneutdc_common.shared` (the parameters every node reads),
:mod:`~pneutdc_common.topics` (every topic and named-vector layout),
:mod:`~pneutdc_common.samples` (stamp pairing at the node boundary),
:mod:`~pneutdc_common.safety` (latches and watchdogs with an injected clock),
:mod:`~pneutdc_common.timing`, :mod:`~pneutdc_common.cdr` (raw CDR codecs),
:mod:`~pneutdc_common.filters` (discrete filters of Eq. 12 and the compensator) and
:mod:`~pneutdc_common.calibration`. The ROS 2 plumbing of the node shells is the
:mod:`pneutdc_common.ros` subpackage.
"""

__version__ = '0.2.0'
