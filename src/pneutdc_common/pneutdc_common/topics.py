"""Every topic of the pneutdc graph, its message type, and the layouts of the named vectors.

ROS-free: the nodes, the recorder, the fault injector, the analysis and the tests take topic
names and vector layouts from here and nowhere else. Names are relative (so several
isolators can run side by side in namespaces) except ``/diagnostics`` and ``/clock``.

Named vectors
    ``payload/state_estimate`` and ``tdc/pressure_demand`` are sensor_msgs/JointState
    messages used as stamped vectors of named SI values, in ``position``:
    :data:`STATE_NAMES` and :data:`DEMAND_NAMES` give the names in their order.

Examples
--------
>>> LOOP_TOPICS[PAYLOAD_ACCEL]
'sensor_msgs/msg/Imu'
>>> STATE_NAMES.index('chamber_pressure_filtered')
3
"""

from __future__ import annotations

__all__ = [
    'BASE_ACCEL',
    'CHAMBER_PRESSURE',
    'CLOCK',
    'DAQ_ANALOG_IN',
    'DAQ_ANALOG_OUT',
    'DEMAND_NAMES',
    'DIAGNOSTICS',
    'LOOP_TOPICS',
    'MOUNT_NAMESPACES',
    'PAYLOAD_ACCEL',
    'PRESSURE_DEMAND',
    'RECORDER_READY',
    'STATE_ESTIMATE',
    'STATE_NAMES',
    'STATIC_PRESSURE',
    'TDC_ACTIVE',
    'TRANSMISSIBILITY_CURVES',
    'VALVE_COMMAND',
    'VALVE_COMMAND_STAMPED',
    'VALVE_NAMES',
    'VALVE_STATE',
    'mount_topic',
]

#: Base (floor) acceleration, sensor_msgs/Imu ``linear_acceleration.z`` [m/s^2].
BASE_ACCEL = 'base/accel'
#: Payload acceleration, sensor_msgs/Imu ``linear_acceleration.z`` [m/s^2].
PAYLOAD_ACCEL = 'payload/accel'
#: Chamber pressure, sensor_msgs/FluidPressure, *absolute* [Pa].
CHAMBER_PRESSURE = 'chamber/pressure'
#: State estimate of the payload, named vector :data:`STATE_NAMES`.
STATE_ESTIMATE = 'payload/state_estimate'
#: Desired dynamic chamber pressure, named vector :data:`DEMAND_NAMES`.
PRESSURE_DEMAND = 'tdc/pressure_demand'
#: Valve command, std_msgs/Float64 [V] (a pressure [Pa] with the ideal actuator).
VALVE_COMMAND = 'valve/command'
#: The same command stamped with the pressure sample it answers, named vector
#: :data:`VALVE_NAMES` (a rig or a bag can align a command with the pressure it caused).
VALVE_COMMAND_STAMPED = 'valve/command_stamped'
#: The compensator's state, diagnostic_msgs/DiagnosticStatus, latched: whether the valve is
#: driven (``values``: ``state`` passive | warming | driving | tripped | inactive, ``fault``).
VALVE_STATE = 'valve/state'
#: The static chamber pressure P0 the state estimator measured, std_msgs/Float64 [Pa],
#: latched (when ``static_pressure`` is 0: measured at start).
STATIC_PRESSURE = 'chamber/static_pressure'
#: TDC on (including the ramp), std_msgs/Bool, latched.
TDC_ACTIVE = 'tdc/active'
#: The recorder's "every recorded topic has a publisher", std_msgs/Bool, latched.
RECORDER_READY = 'recorder/ready'
#: Node status, diagnostic_msgs/DiagnosticArray.
DIAGNOSTICS = '/diagnostics'
#: Simulated time of a lockstep run, rosgraph_msgs/Clock.
CLOCK = '/clock'
#: One DAQ scan of every channel [V], std_msgs/Float64MultiArray (the rig's DAQ driver).
DAQ_ANALOG_IN = 'daq/analog_in'
#: Valve voltage to the DAQ [V], std_msgs/Float64.
DAQ_ANALOG_OUT = 'daq/analog_out'

#: The live view's running transmissibility, std_msgs/Float64MultiArray (rows: frequency
#: [Hz], |T|, phase [deg], coherence; ``pneutdc_analysis.live``).
TRANSMISSIBILITY_CURVES = 'transmissibility/curves'

#: Names in :data:`STATE_ESTIMATE` (SI units; the pressure is dynamic, P0 removed).
STATE_NAMES: tuple[str, ...] = (
    'payload_displacement',
    'payload_velocity',
    'payload_accel_filtered',
    'chamber_pressure_filtered',
)
#: Names in :data:`PRESSURE_DEMAND`: the desired dynamic pressure [Pa] and the bumpless
#: ramp factor in [0, 1] (the compensator drives the valve only while it is > 0).
DEMAND_NAMES: tuple[str, ...] = ('desired_pressure', 'blend')
#: Names in :data:`VALVE_COMMAND_STAMPED`: the valve voltage [V].
VALVE_NAMES: tuple[str, ...] = ('valve_voltage',)

#: The control-loop topics the recorder records by default, and their message types.
LOOP_TOPICS: dict[str, str] = {
    BASE_ACCEL: 'sensor_msgs/msg/Imu',
    PAYLOAD_ACCEL: 'sensor_msgs/msg/Imu',
    CHAMBER_PRESSURE: 'sensor_msgs/msg/FluidPressure',
    STATE_ESTIMATE: 'sensor_msgs/msg/JointState',
    PRESSURE_DEMAND: 'sensor_msgs/msg/JointState',
    VALVE_COMMAND: 'std_msgs/msg/Float64',
    VALVE_COMMAND_STAMPED: 'sensor_msgs/msg/JointState',
    TDC_ACTIVE: 'std_msgs/msg/Bool',
    VALVE_STATE: 'diagnostic_msgs/msg/DiagnosticStatus',
    DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
}


#: The four-mount table: each mount's topics live under its own namespace, in the mount order
#: of :data:`pneutdc_common.rigid.MOUNT_NAMES` (front left, front right, rear left, rear
#: right). ``mount_fl/payload/accel`` is the accelerometer on the top above the front-left
#: mount; ``mount_fl/valve/command`` drives its valve.
MOUNT_NAMESPACES: tuple[str, ...] = ('mount_fl', 'mount_fr', 'mount_rl', 'mount_rr')


def mount_topic(mount: int, topic: str) -> str:
    """The relative name of ``topic`` of mount number ``mount`` (0-3) of the table.

    Examples
    --------
    >>> mount_topic(0, PAYLOAD_ACCEL)
    'mount_fl/payload/accel'
    """
    return f'{MOUNT_NAMESPACES[mount]}/{topic}'
