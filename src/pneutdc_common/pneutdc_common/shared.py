"""Parameters every node of the graph reads, and the sensor frame ids.

:data:`SHARED_PARAMETERS` form the ``/**`` section of the graph's parameter file; every
node declares them. :data:`FRAME_ID_PARAMETERS` name the frames of the three sensor topics.
"""

from __future__ import annotations

from pneutdc_common.paramspec import ParamSpec

__all__ = ['FRAME_ID_PARAMETERS', 'MANAGED_PARAMETERS', 'SHARED_PARAMETERS']

S = ParamSpec

#: Parameters every node reads (``/**`` in config/pneutdc.yaml).
SHARED_PARAMETERS: tuple[ParamSpec, ...] = (
    S('sample_rate', 1000.0, 'control-loop sample rate', 'Hz', 10.0, 20000.0, read_only=True),
    S(
        'static_pressure',
        3.51e5,
        'absolute static chamber pressure P0 (the dynamic pressure of Eq. 2 is the absolute '
        'pressure minus P0); 0: the state estimator measures it over its first second',
        'Pa',
        0.0,
        2.0e6,
        read_only=True,
    ),
)


#: frame_id parameters of the three sensor topics, shared by the plant simulator and the
#: rig bridge (node parameters; the messages are built in :mod:`pneutdc_common.ros.spin`).
FRAME_ID_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('base_frame_id', 'base', 'frame_id of the base accelerometer', read_only=True),
    ParamSpec(
        'payload_frame_id', 'payload', 'frame_id of the payload accelerometer', read_only=True
    ),
    ParamSpec(
        'chamber_frame_id', 'chamber', 'frame_id of the chamber pressure sensor', read_only=True
    ),
)

#: Parameters of every managed (lifecycle) loop node (pneutdc_common.ros.lifecycle).
MANAGED_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'autostart',
        True,
        'configure at start and activate once the inputs allow it (false: wait for a '
        'lifecycle manager to drive ~/change_state)',
        read_only=True,
    ),
    S(
        'activation_requires_input',
        True,
        'activation needs every input flowing (false for a lockstep plant that starts only '
        'once the chain is active)',
        read_only=True,
    ),
)
