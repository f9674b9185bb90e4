# Example overlay: the pneutdc controller chain behind a lab's own sensor and valve drivers.
#
# Given after config/pneutdc.yaml (it wins), with remaps to the driver's topics, e.g.
#
#   state_estimator --ros-args --params-file config/own_driver.example.yaml \
#       -r payload/accel:=/lab/imu_table -r chamber/pressure:=/lab/chamber_gauge
#   tdc_controller --ros-args --params-file config/own_driver.example.yaml
#   actuator_compensator --ros-args --params-file config/own_driver.example.yaml \
#       -r chamber/pressure:=/lab/chamber_gauge -r valve/command:=/lab/valve_volts
#
# The driver this describes (the one tests/graph/test_own_driver.py runs):
# * publishes sensor_msgs/Imu of the table with best-effort QoS (qos_profile_sensor_data),
#   reporting gravity as REP-145 says (+9.80665 m/s^2 on z at rest), in frame table_imu;
# * publishes sensor_msgs/FluidPressure as *gauge* pressure [Pa], frame chamber_sensor,
#   stamped 0.3 ms after the accelerometer sample of the same instant;
# * takes std_msgs/Float64 valve volts;
# * runs on its own 1 kHz clock, like a DAQ.
# Every value below is explained in docs/parameters.md; the README's "Bring your own driver"
# says how to check the wiring on /diagnostics.
#
# Only node sections ('/**/<node>'), no '/**' section: rclpy orders the sections of all
# files and -p by where each section name first appears, and -p goes into '/**'; a '/**'
# section here would put every later -p *before* the node sections and make it lose
# (docs/design.md, finding F3). Without one, a -p given after this file wins.

'/**/state_estimator':
  ros__parameters:
    # measured by the state estimator over its first second (valve at bias), shared with
    # the compensator on chamber/static_pressure
    static_pressure: 0.0
    accel_gravity: 9.80665
    payload_frame_id: table_imu
    pressure_reference: gauge
    chamber_frame_id: chamber_sensor
    pressure_stamp_offset: 0.0003

'/**/actuator_compensator':
  ros__parameters:
    static_pressure: 0.0  # take the estimator's measurement
    pressure_reference: gauge
    chamber_frame_id: chamber_sensor
    pressure_stamp_offset: 0.0003

'/**/tdc_controller':
  ros__parameters:
    enabled: false
