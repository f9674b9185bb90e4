# ROS 2 parameters of the pneutdc node graph (ros2 run ... --ros-args --params-file).
# Precedence: the declared defaults, then the sections of every --params-file and of -p;
# rclpy ranks the sections by where each section name first appears (a later one wins) and
# puts -p into '/**', so a -p given after the files wins over every node section that
# appeared before the first '/**' section (a node refuses a -p that lost, exit 2).
# pneutdc-launch passes this file, then --params, then its --set and experiment settings.
# This file sets only what differs from the defaults, in node sections only.
# Below: what this file sets, then every declared parameter with its default, as
# comments: uncomment a section header, "ros__parameters:" and the lines you change.
# Units are SI; ranges are inclusive. /**/<node> matches the node in any namespace.

# '/**/plant_sim':
#   ros__parameters:
#     # single: one isolator (the paper's), topics base/accel, payload/accel, chamber/pressure, valve/command; table: a rigid top on four isolators, the same topics under mount_fl, mount_fr, mount_rl, mount_rr (docs/table.md) (single | table)
#     plant: single
#     # lockstep: deterministic, publishes /clock; realtime: 1 kHz wall clock (lockstep | realtime)
#     clock_mode: lockstep
#     # samples from reading sample k to its valve command taking effect (lockstep; realtime is 1 by construction) [samples] (range 0 .. 100)
#     command_latency: 1
#     # stop after this much simulated time (0: run until shut down) [s] (range 0 .. 1e+07)
#     duration: 0.0
#     # wait up to this long for the controller (and the recorder, if waited for) before the first sample; then start anyway with the valve at bias [s] (range 0 .. 600)
#     start_delay: 20.0
#     # lockstep: start only once the recorder reports every recorded topic has a publisher (pneutdc-launch sets this when it records)
#     wait_for_recorder: false
#     # lockstep: comma-separated managed nodes (e.g. state_estimator,tdc_controller,actuator_compensator) that must report active on ~/get_state before the first sample (pneutdc-launch sets this)
#     wait_for_active: ''
#     # comma-separated managed nodes asked to deactivate (~/change_state), in this order, each once the previous answered, after the last sample of a run with a duration was answered, so that the end of the samples is not a silence fault (pneutdc-launch sets this: the TDC first)
#     deactivate_at_end: ''
#     # lockstep: wall time to wait for a valve command before holding the last one and counting it missing [s] (range 0.001 .. 60)
#     command_timeout: 1.0
#     # realtime: no valve command for more than this many samples (ticks and as many periods of wall time): the valve input goes to valve_bias_voltage on every sample until commands return (the rig side goes safe without the network) [samples] (range 1 .. 100000)
#     command_timeout_samples: 10
#     # write run statistics (samples, commands, missing/late, latency percentiles) as JSON to this file when the run ends
#     stats_file: ''
#     # publish /clock every this many samples (lockstep) [samples] (range 1 .. 1000)
#     clock_period: 1
#     # m, payload on the mount (Table 1) [kg] (range 0.001 .. 100000)
#     payload_mass: 87.0
#     # V, chamber volume (Table 1) [m^3] (range 1e-07 .. 10)
#     chamber_volume: 0.0002978
#     # Ap, effective piston area (Table 1) [m^2] (range 1e-06 .. 10)
#     piston_area: 0.002518
#     # kappa (Table 1) (range 1 .. 2)
#     heat_capacity_ratio: 1.4
#     # c_d, diaphragm damping (Table 1) [N s/m] (range 0 .. 1e+07)
#     diaphragm_damping: 287.0
#     # k_d, diaphragm stiffness (Table 1) [N/m] (range 0 .. 1e+09)
#     diaphragm_stiffness: 11200.0
#     # shape of the base acceleration between samples (cubic | linear | zoh)
#     base_interpolation: cubic
#     # valve: G(s) + delay + 0-5 V (commands in volts); ideal: the chamber pressure is the command (Pa) (valve | ideal)
#     actuator: valve
#     # K of the true valve-tube-chamber, Eq. (14) [Pa/(V s)] (range 1 .. 1e+09)
#     valve_gain: 27180.0
#     # a of the true valve-tube-chamber, Eq. (14) [rad/s] (range 0 .. 10000)
#     valve_pole: 0.1045
#     # unmodelled valve/tube transport delay [s] (range 0 .. 1)
#     transport_delay: 0.011
#     # extra first-order tube lag corner (0: none) [Hz] (range 0 .. 500)
#     tube_cutoff: 0.0
#     # amplitude dependence of the valve gain, K (p_rms/p_ref)^exponent (0: none) (range -2 .. 2)
#     amplitude_exponent: 0.0
#     # p_ref of the amplitude dependence [Pa] (range 0.001 .. 1e+06)
#     amplitude_reference: 300.0
#     # valve voltage that holds P0 in the true valve [V] (range -10 .. 10)
#     valve_bias_voltage: 2.5
#     # lower end of the valve input range [V] (range -10 .. 10)
#     valve_min_voltage: 0.0
#     # upper end of the valve input range [V] (range -10 .. 10)
#     valve_max_voltage: 5.0
#     # payload accelerometer white noise, rms per sample [m/s^2] (range 0 .. 10)
#     payload_accel_noise: 5.0e-06
#     # base accelerometer white noise, rms per sample [m/s^2] (range 0 .. 10)
#     base_accel_noise: 5.0e-06
#     # pressure sensor white noise, rms per sample [Pa] (range 0 .. 10000)
#     pressure_noise: 0.05
#     # payload accelerometer DC offset [m/s^2] (range -10 .. 10)
#     payload_accel_offset: 0.0
#     # base accelerometer DC offset [m/s^2] (range -10 .. 10)
#     base_accel_offset: 0.0
#     # pressure sensor DC offset [Pa] (range -100000 .. 100000)
#     pressure_offset: 0.0
#     # ground excitation (random | criterion | sine | sweep | none)
#     ground_kind: random
#     # rms base velocity (random, sine, sweep) [m/s] (range 0 .. 1)
#     ground_rms_velocity: 3.0e-05
#     # lower edge of the ground spectrum (or sweep start) [Hz] (range 0 .. 500)
#     ground_band_low: 0.5
#     # upper edge of the ground spectrum (or sweep stop) [Hz] (range 0.01 .. 500)
#     ground_band_high: 100.0
#     # criterion the ground is shaped to (ground_kind criterion)
#     ground_criterion: VC-C
#     # frequency of the sine excitation [Hz] (range 0.01 .. 500)
#     ground_frequency: 5.0
#     # length of the generated ground record; it repeats after this [s] (range 1 .. 7200)
#     ground_period: 400.0
#     # seed of the ground record and the sensor noise (range 0 .. 2.14748e+09)
#     seed: 0
#     # four-mount table: mass of the rigid top with its payload (4 x 87 kg) [kg] (range 0.001 .. 1e+06)
#     table_mass: 348.0
#     # four-mount table: inertia about the y axis through the centre of gravity (default: a uniform 1.2 m long top, M L^2 / 12) [kg m^2] (range 1e-06 .. 1e+06)
#     table_inertia_pitch: 41.76
#     # four-mount table: inertia about the x axis through the centre of gravity (default: a uniform 0.9 m wide top, M W^2 / 12) [kg m^2] (range 1e-06 .. 1e+06)
#     table_inertia_roll: 23.49
#     # four-mount table: x offset of the centre of gravity from the mounts centre [m] (range -10 .. 10)
#     table_cog_x: 0.08
#     # four-mount table: y offset of the centre of gravity from the mounts centre [m] (range -10 .. 10)
#     table_cog_y: -0.05
#     # four-mount table: the mounts are at x = +-table_mount_x [m] (range 0.001 .. 10)
#     table_mount_x: 0.5
#     # four-mount table: the mounts are at y = +-table_mount_y [m] (range 0.001 .. 10)
#     table_mount_y: 0.35
#     # four-mount table: ambient pressure; each static gauge pressure is proportional to its mount load (static_pressure for payload_mass) [Pa] (range 0 .. 1e+06)
#     atmospheric_pressure: 101325.0
#     # four-mount table: rms angular velocity of the floor tilt about y (band-limited random in the ground band, its own seed) [rad/s] (range 0 .. 1)
#     floor_pitch_rms_rate: 2.0e-05
#     # four-mount table: rms angular velocity of the floor tilt about x (band-limited random in the ground band, its own seed) [rad/s] (range 0 .. 1)
#     floor_roll_rms_rate: 2.0e-05
#     # four-mount table: rms velocity of the floor motion under each mount that is independent of the other mounts (band-limited random in the ground band) [m/s] (range 0 .. 1)
#     floor_incoherent_rms_velocity: 3.0e-06
#     # frame_id of the base accelerometer
#     base_frame_id: base
#     # frame_id of the payload accelerometer
#     payload_frame_id: payload
#     # frame_id of the chamber pressure sensor
#     chamber_frame_id: chamber

# '/**/state_estimator':
#   ros__parameters:
#     # 2nd-order Butterworth cut-off on the acceleration (and pressure); 0 disables; below Nyquist [Hz] (range 0 .. 10000)
#     lowpass_cutoff: 40.0
#     # Butterworth order (range 1 .. 8)
#     lowpass_order: 2
#     # a/2pi of the modified integrator 1/(s+a), Eq. (12); 0 = ideal integrator [Hz] (range 0 .. 100)
#     integrator_corner: 0.5
#     # discretisation of the integrators (bilinear | backward_diff | zoh)
#     integrator_method: bilinear
#     # apply the same low-pass to the chamber pressure so the delayed (acceleration, pressure) pair stays consistent
#     filter_pressure: true
#     # a channel missing for more than this many samples is stale: the estimate is no longer published (downstream goes safe) and diagnostics say which topic [samples] (range 1 .. 1000)
#     stale_samples: 5
#     # a channel more than stale_samples behind is stale once the other channel has kept arriving this long without it (a pause of the whole machine does not count) [s] (range 0 .. 10)
#     stale_time: 0.05
#     # no input at all for this long (wall clock, once running): diagnostics ERROR [s] (range 0.001 .. 60)
#     input_timeout: 0.5
#     # largest accepted |payload acceleration|; beyond it a sample is rejected (PCB 393B05: +/-0.5 g) [m/s^2] (range 1e-06 .. 10000)
#     accel_range: 4.9
#     # largest accepted |dynamic chamber pressure|; beyond it a sample is rejected (PCB 106B at 43 mV/kPa: +/-5 V = +/-116 kPa) [Pa] (range 0.001 .. 1e+07)
#     pressure_range: 116000.0
#     # what the payload accelerometer reads at rest on z, subtracted (REP-145 IMUs that report the specific force: 9.80665; seismic accelerometers: 0) [m/s^2] (range -20 .. 20)
#     accel_gravity: 0.0
#     # DC offset of the payload accelerometer, subtracted [m/s^2] (range -10 .. 10)
#     accel_offset: 0.0
#     # largest plausible mean of the payload acceleration over a quarter second; beyond it the input is refused with an ERROR (gravity not removed, a large offset) [m/s^2] (range 0.001 .. 100)
#     accel_dc_limit: 0.5
#     # frame_id expected on payload/accel ('' accepts any); others are rejected
#     payload_frame_id: payload
#     # what chamber/pressure carries: absolute pressure (sensor_msgs/FluidPressure) or gauge pressure (above the atmosphere) (absolute | gauge)
#     pressure_reference: absolute
#     # added to a gauge pressure to make it absolute [Pa] (range 50000 .. 120000)
#     atmospheric_pressure: 101325.0
#     # DC offset of the pressure sensor, subtracted [Pa] (range -100000 .. 100000)
#     pressure_offset: 0.0
#     # largest plausible mean of the dynamic chamber pressure over a quarter second; beyond it the input is refused with an ERROR (gauge and absolute pressure swapped, a wrong static_pressure) [Pa] (range 1 .. 1e+06)
#     pressure_dc_limit: 20000.0
#     # largest change of the chamber pressure from one sample to the next; a larger step (no valve can make it: a driver that switched between gauge and absolute pressure, a sensor re-zeroed) is rejected with an ERROR until the pressure is back [Pa] (range 1 .. 1e+06)
#     pressure_step_limit: 5000.0
#     # frame_id expected on chamber/pressure ('' accepts any); others are rejected
#     chamber_frame_id: chamber
#     # largest distance of a stamp from its sample time, in sample periods: inputs stamped this close to one sample pair; further off, they are rejected and reported [periods] (range 0 .. 0.5)
#     pair_tolerance: 0.4
#     # how much later chamber/pressure is stamped than payload/accel for the same sample (two drivers, a multiplexed ADC); subtracted before pairing [s] (range -0.1 .. 0.1)
#     pressure_stamp_offset: 0.0
#     # configure at start and activate once the inputs allow it (false: wait for a lifecycle manager to drive ~/change_state)
#     autostart: true
#     # activation needs every input flowing (false for a lockstep plant that starts only once the chain is active)
#     activation_requires_input: true

# '/**/tdc_controller':
#   ros__parameters:
#     # b, TDC gain (second element of Bc+); stable range (0, 2 m/Ap), warning above m/Ap [Pa s^2/m] (range 0 .. 1e+07)
#     gain: 35000.0
#     # fm, natural frequency of the reference model [Hz] (range 0.001 .. 100)
#     reference_frequency: 0.5
#     # zeta of the reference model (range 0 .. 10)
#     reference_damping: 1.0
#     # L, time delay of the TDC in samples [samples] (range 1 .. 1000)
#     delay_samples: 1
#     # source of u(t-L): measured chamber pressure or the controller's own past command (measured | commanded)
#     delayed_input: measured
#     # clamp of the desired dynamic pressure [Pa] (range 0.001 .. 1e+06)
#     output_limit: 5000.0
#     # bumpless enable/disable ramp [s] (range 0 .. 60)
#     ramp_time: 0.1
#     # |payload acceleration| that counts as diverging [m/s^2] (range 1e-06 .. 100)
#     divergence_accel: 0.1
#     # averaging time of the divergence detector (acceleration over divergence_accel, demand windup_margin from the measured pressure, or at output_limit); 0 disables it [s] (range 0 .. 10)
#     divergence_time: 0.05
#     # delayed_input commanded: the stored command stays within this of the measured pressure (anti-windup) [Pa] (range 0.001 .. 1e+06)
#     windup_margin: 500.0
#     # a gap of more than this many samples in the state estimate trips TDC off [samples] (range 1 .. 1000)
#     stale_samples: 5
#     # no state estimate for this long (wall clock, once running) trips TDC off [s] (range 0.001 .. 60)
#     input_timeout: 0.5
#     # controller's value of m (for the bound on b) [kg] (range 0.001 .. 100000)
#     payload_mass: 87.0
#     # controller's value of Ap (for the bound on b) [m^2] (range 1e-06 .. 10)
#     piston_area: 0.002518
#     # TDC on at start (otherwise switch on with the ~/enable service)
#     enabled: false
#     # configure at start and activate once the inputs allow it (false: wait for a lifecycle manager to drive ~/change_state)
#     autostart: true
#     # activation needs every input flowing (false for a lockstep plant that starts only once the chain is active)
#     activation_requires_input: true

# '/**/actuator_compensator':
#   ros__parameters:
#     # K of the valve model G(s) = K/(s+a), Eq. (14) [Pa/(V s)] (range 1 .. 1e+09)
#     model_gain: 27180.0
#     # a of the valve model, Eq. (14) [rad/s] (range 0 .. 10000)
#     model_pole: 0.1045
#     # Kp of the PD feedback, Table 2 [V/V] (range 0 .. 1e+06)
#     proportional_gain: 15.0
#     # Kd of the PD feedback, Table 2 [V s/V] (range 0 .. 10000)
#     derivative_gain: 0.1
#     # units of the pressure error the PD gains act on (sensor_volts | kilopascal | pascal)
#     error_units: sensor_volts
#     # pressure sensor sensitivity (43 mV/kPa) [V/Pa] (range 1e-09 .. 1)
#     sensor_sensitivity: 4.2999999999999995e-05
#     # corner of the realisable derivatives (0: backward difference); below Nyquist [Hz] (range 0 .. 10000)
#     derivative_cutoff: 0.0
#     # valve voltage that holds P0 (the passive command) [V] (range -10 .. 10)
#     bias_voltage: 2.5
#     # largest live change of bias_voltage (and none while the valve is driven): the bias is the valve's hold voltage, a property of the rig [V] (range 0 .. 1)
#     bias_step_limit: 0.05
#     # with the valve at bias, a chamber pressure moving further than this from P0 within hold_drift_time is an ERROR naming the drift and the bias (0: off) [Pa] (range 0 .. 1e+06)
#     hold_drift_band: 5000.0
#     # the window of hold_drift_band [s] (range 0.1 .. 600)
#     hold_drift_time: 5.0
#     # valve range, low end (commands are clamped) [V] (range -10 .. 10)
#     min_voltage: 0.0
#     # valve range, high end [V] (range -10 .. 10)
#     max_voltage: 5.0
#     # use the inverse-model feedforward
#     feedforward: true
#     # use the PD feedback
#     feedback: true
#     # valve clamped in more than half of the samples over this time: trip to bias; 0 = off [s] (range 0 .. 10)
#     saturation_time: 0.1
#     # a desired pressure older than this many samples (by stamp, against the measured pressure) trips the valve to bias [samples] (range 1 .. 1000)
#     stale_samples: 5
#     # a desired pressure more than stale_samples behind is stale once pressure samples have kept arriving this long without a demand (a pause of the whole machine does not count) [s] (range 0 .. 10)
#     stale_time: 0.05
#     # no chamber pressure for this long (wall clock, once running): trip, valve to bias [s] (range 0.001 .. 60)
#     input_timeout: 0.5
#     # largest accepted |dynamic chamber pressure| or |desired pressure| at the node boundary; beyond it a sample is rejected [Pa] (range 0.001 .. 1e+07)
#     pressure_range: 116000.0
#     # what chamber/pressure carries: absolute pressure (sensor_msgs/FluidPressure) or gauge pressure (above the atmosphere) (absolute | gauge)
#     pressure_reference: absolute
#     # added to a gauge pressure to make it absolute [Pa] (range 50000 .. 120000)
#     atmospheric_pressure: 101325.0
#     # DC offset of the pressure sensor, subtracted [Pa] (range -100000 .. 100000)
#     pressure_offset: 0.0
#     # largest plausible mean of the dynamic chamber pressure over a quarter second; beyond it the input is refused with an ERROR (gauge and absolute pressure swapped, a wrong static_pressure) [Pa] (range 1 .. 1e+06)
#     pressure_dc_limit: 20000.0
#     # largest change of the chamber pressure from one sample to the next; a larger step (no valve can make it: a driver that switched between gauge and absolute pressure, a sensor re-zeroed) is rejected with an ERROR until the pressure is back [Pa] (range 1 .. 1e+06)
#     pressure_step_limit: 5000.0
#     # frame_id expected on chamber/pressure ('' accepts any); others are rejected
#     chamber_frame_id: chamber
#     # largest distance of a stamp from its sample time, in sample periods: inputs stamped this close to one sample pair; further off, they are rejected and reported [periods] (range 0 .. 0.5)
#     pair_tolerance: 0.4
#     # how much later chamber/pressure is stamped than payload/accel for the same sample (two drivers, a multiplexed ADC); subtracted before pairing [s] (range -0.1 .. 0.1)
#     pressure_stamp_offset: 0.0
#     # configure at start and activate once the inputs allow it (false: wait for a lifecycle manager to drive ~/change_state)
#     autostart: true
#     # activation needs every input flowing (false for a lockstep plant that starts only once the chain is active)
#     activation_requires_input: true

# '/**/valve_excitation':
#   ros__parameters:
#     # valve: a voltage about the bias on valve/command (FRF_VP, Eq. 13); pressure_demand: a desired pressure on tdc/pressure_demand for the compensator (FRF_DP, Eq. 16) (valve | pressure_demand)
#     target: valve
#     # band-limited random, stepped sine (log-spaced) or logarithmic sweep (random | stepped_sine | sweep)
#     signal: random
#     # rms of the valve voltage about the bias (target valve; the paper: 31.3 mV) [V] (range 0 .. 5)
#     amplitude: 0.0313
#     # rms of the desired pressure (target pressure_demand; the paper: 1.6, 8, 80 Pa) [Pa] (range 0 .. 100000)
#     demand_amplitude: 8.0
#     # lower edge of the random band, first frequency of the stepped sine and the sweep [Hz] (range 0.0001 .. 10000)
#     band_low: 0.05
#     # upper edge of the random band, last frequency of the stepped sine and the sweep [Hz] (range 0.0001 .. 10000)
#     band_high: 50.0
#     # length of the excitation [s] (range 0.01 .. 100000)
#     duration: 200.0
#     # idle command (bias, or no demand) from the first pressure sample to the excitation [s] (range 0 .. 3600)
#     lead_in: 2.0
#     # raised-cosine fade in and out [s] (range 0 .. 3600)
#     taper: 1.0
#     # frequencies of the stepped sine (range 1 .. 1000)
#     steps: 24
#     # seed of the random phases (range 0 .. 2.14748e+09)
#     seed: 0
#     # valve voltage that holds P0: the idle command [V] (range -10 .. 10)
#     bias_voltage: 2.5
#     # valve range, low end (a valve excitation that would leave the range is refused) [V] (range -10 .. 10)
#     min_voltage: 0.0
#     # valve range, high end [V] (range -10 .. 10)
#     max_voltage: 5.0
#     # stop (idle command) when the chamber pressure moves further than this from its value at the start of the run (0: no limit) [Pa] (range 0 .. 1e+06)
#     pressure_limit: 20000.0
#     # stop when a pressure stamp is further ahead of the previous one than this [s] (range 0.001 .. 3600)
#     max_gap: 1.0
#     # stop at once on an ERROR on /diagnostics from another node of the namespace (and refuse to start while one stands)
#     stop_on_error: true
#     # write the outcome of the run (state, reason, samples excited, clamps) as JSON to this file when the run ends
#     stats_file: ''
#     # frame_id expected on chamber/pressure ('' accepts any); others are rejected
#     chamber_frame_id: chamber
#     # configure at start and activate once the inputs allow it (false: wait for a lifecycle manager to drive ~/change_state)
#     autostart: true
#     # activation needs every input flowing (false for a lockstep plant that starts only once the chain is active)
#     activation_requires_input: true

# '/**/recorder':
#   ros__parameters:
#     # bag directory to create (must not exist); '' = runs/bag-<time>
#     path: ''
#     # rosbag2 storage plugin (mcap | sqlite3)
#     storage: mcap
#     # comma-separated topics to record; an entry "name:pkg/msg/Type" adds a topic of another type
#     topics: base/accel,payload/accel,chamber/pressure,payload/state_estimate,tdc/pressure_demand,valve/command,valve/command_stamped,tdc/active,valve/state,/diagnostics
#     # seconds between flushes to disk: a crash loses at most this much [s] (range 0.01 .. 60)
#     flush_period: 1.0
#     # refuse to start with less free disk space than this [B] (range 0 .. 1e+15)
#     min_free_bytes: 50000000.0
#     # subscription queue of the recorder (reliable): room to absorb a slow disk [messages] (range 1 .. 1e+06)
#     queue_depth: 10000

# '/**/sensor_bridge':
#   ros__parameters:
#     # DAQ scans in (Float64MultiArray, V)
#     daq_input_topic: daq/analog_in
#     # valve voltage out to the DAQ (Float64, V)
#     daq_output_topic: daq/analog_out
#     # scan index of the payload accelerometer (range 0 .. 1023)
#     payload_accel_channel: 0
#     # scan index of the base accelerometer (range 0 .. 1023)
#     base_accel_channel: 1
#     # scan index of the dynamic chamber pressure sensor (range 0 .. 1023)
#     pressure_channel: 2
#     # scan index of the DAQ sample counter (-1: none; scans are counted instead) (range -1 .. 1023)
#     counter_channel: 3
#     # payload accelerometer: volts per SI unit [V/(m/s^2)] (range 1e-12 .. 1e+12)
#     payload_accel_sensitivity: 1.0197162129779282
#     # payload accelerometer: SI value that reads 0 V (subtracted after scaling back) [m/s^2] (range -1e+09 .. 1e+09)
#     payload_accel_cal_offset: 0.0
#     # payload accelerometer: +1, or -1 for a sensor mounted upside down (range -1 .. 1)
#     payload_accel_sign: 1
#     # payload accelerometer: output range of the sensor electronics, +/- volts; beyond it the scan is rejected [V] (range 1e-06 .. 1000)
#     payload_accel_full_scale: 5.0
#     # payload accelerometer: white noise rms per sample, published as the message variance (noise^2) [m/s^2] (range 0 .. 1e+06)
#     payload_accel_noise: 5.0e-06
#     # base accelerometer: volts per SI unit [V/(m/s^2)] (range 1e-12 .. 1e+12)
#     base_accel_sensitivity: 1.0197162129779282
#     # base accelerometer: SI value that reads 0 V (subtracted after scaling back) [m/s^2] (range -1e+09 .. 1e+09)
#     base_accel_cal_offset: 0.0
#     # base accelerometer: +1, or -1 for a sensor mounted upside down (range -1 .. 1)
#     base_accel_sign: 1
#     # base accelerometer: output range of the sensor electronics, +/- volts; beyond it the scan is rejected [V] (range 1e-06 .. 1000)
#     base_accel_full_scale: 5.0
#     # base accelerometer: white noise rms per sample, published as the message variance (noise^2) [m/s^2] (range 0 .. 1e+06)
#     base_accel_noise: 5.0e-06
#     # dynamic pressure sensor: volts per SI unit [V/Pa] (range 1e-12 .. 1e+12)
#     pressure_sensitivity: 4.2999999999999995e-05
#     # dynamic pressure sensor: SI value that reads 0 V (subtracted after scaling back) [Pa] (range -1e+09 .. 1e+09)
#     pressure_cal_offset: 0.0
#     # dynamic pressure sensor: +1, or -1 for a sensor mounted upside down (range -1 .. 1)
#     pressure_sign: 1
#     # dynamic pressure sensor: output range of the sensor electronics, +/- volts; beyond it the scan is rejected [V] (range 1e-06 .. 1000)
#     pressure_full_scale: 5.0
#     # dynamic pressure sensor: white noise rms per sample, published as the message variance (noise^2) [Pa] (range 0 .. 1e+06)
#     pressure_noise: 0.05
#     # lower end of the valve input range (commands below are clamped) [V] (range -10 .. 10)
#     valve_min_voltage: 0.0
#     # upper end of the valve input range (commands above are clamped) [V] (range -10 .. 10)
#     valve_max_voltage: 5.0
#     # valve voltage that holds P0 (the rig's, measured when commissioning); sent for a NaN/inf command, on a command timeout and while two nodes command the valve. Set at start only: a plausible wrong value set live would make the safe state drain or fill the chamber [V] (range -10 .. 10)
#     valve_bias_voltage: 2.5
#     # no valve command for this many DAQ scans (the controller stopped): the output goes to valve_bias_voltage, on every scan, until commands return [samples] (range 1 .. 100000)
#     command_timeout_scans: 10
#     # answer a rejected scan with the held valve output on the DAQ output topic, so a DAQ driver that waits for one output per scan never stalls
#     hold_on_reject: true
#     # stop after this much DAQ time, counted in DAQ samples (0: run until shut down) [s] (range 0 .. 1e+07)
#     duration: 0.0
#     # frame_id of the base accelerometer
#     base_frame_id: base
#     # frame_id of the payload accelerometer
#     payload_frame_id: payload
#     # frame_id of the chamber pressure sensor
#     chamber_frame_id: chamber

# '/**/table_controller':
#   ros__parameters:
#     # modal: one TDC per heave, pitch, roll; per_mount: four single-mount chains (modal | per_mount)
#     structure: modal
#     # controller's value of the top's mass M [kg] (range 0.001 .. 1e+06)
#     mass: 348.0
#     # controller's value of J about the y axis through the centre of gravity [kg m^2] (range 1e-06 .. 1e+06)
#     inertia_pitch: 41.76
#     # controller's value of J about the x axis through the centre of gravity [kg m^2] (range 1e-06 .. 1e+06)
#     inertia_roll: 23.49
#     # controller's value of the centre of gravity's x offset from the mounts centre [m] (range -10 .. 10)
#     cog_x: 0.08
#     # controller's value of the centre of gravity's y offset from the mounts centre [m] (range -10 .. 10)
#     cog_y: -0.05
#     # the mounts are at x = +-mount_x [m] (range 0.001 .. 10)
#     mount_x: 0.5
#     # the mounts are at y = +-mount_y [m] (range 0.001 .. 10)
#     mount_y: 0.35
#     # controller's value of Ap of every mount [m^2] (range 1e-06 .. 10)
#     piston_area: 0.002518
#     # per_mount: b of every mount TDC over its Eq. (10) bound m_min / Ap (the modal gains are heave/pitch/roll_gain_fraction); stable range (0, 2) (range 0.001 .. 1.999)
#     gain_fraction: 1.0
#     # per_mount: b of every mount TDC; 0: gain_fraction x m_min / Ap (Eq. 10 for the lightest mode a mount takes part in) [Pa s^2/m] (range 0 .. 1e+07)
#     per_mount_gain: 0.0
#     # modal: fm of the heave reference model [Hz] (range 0.001 .. 100)
#     heave_reference_frequency: 0.5
#     # modal: zeta of the heave reference model (range 0 .. 10)
#     heave_reference_damping: 1.0
#     # modal: b of the heave TDC over its Eq. (10) bound M_j / D_j; stable range (0, 2) (range 0.001 .. 1.999)
#     heave_gain_fraction: 1.0
#     # modal: Butterworth cut-off of the heave estimator on its (acceleration, pressure) pair; 0 disables it (docs/table.md: the trade-off) [Hz] (range 0 .. 10000)
#     heave_lowpass_cutoff: 40.0
#     # modal: Butterworth order of the heave estimator (range 1 .. 8)
#     heave_lowpass_order: 2
#     # modal: fm of the pitch reference model [Hz] (range 0.001 .. 100)
#     pitch_reference_frequency: 0.5
#     # modal: zeta of the pitch reference model (range 0 .. 10)
#     pitch_reference_damping: 1.0
#     # modal: b of the pitch TDC over its Eq. (10) bound M_j / D_j; stable range (0, 2) (range 0.001 .. 1.999)
#     pitch_gain_fraction: 1.0
#     # modal: Butterworth cut-off of the pitch estimator on its (acceleration, pressure) pair; 0 disables it (docs/table.md: the trade-off) [Hz] (range 0 .. 10000)
#     pitch_lowpass_cutoff: 40.0
#     # modal: Butterworth order of the pitch estimator (range 1 .. 8)
#     pitch_lowpass_order: 2
#     # modal: fm of the roll reference model [Hz] (range 0.001 .. 100)
#     roll_reference_frequency: 0.5
#     # modal: zeta of the roll reference model (range 0 .. 10)
#     roll_reference_damping: 1.0
#     # modal: b of the roll TDC over its Eq. (10) bound M_j / D_j; stable range (0, 2) (range 0.001 .. 1.999)
#     roll_gain_fraction: 1.0
#     # modal: Butterworth cut-off of the roll estimator on its (acceleration, pressure) pair; 0 disables it (docs/table.md: the trade-off) [Hz] (range 0 .. 10000)
#     roll_lowpass_cutoff: 40.0
#     # modal: Butterworth order of the roll estimator (range 1 .. 8)
#     roll_lowpass_order: 2
#     # a/2pi of the modified integrator 1/(s+a), Eq. (12); 0 = ideal integrator [Hz] (range 0 .. 100)
#     integrator_corner: 0.5
#     # discretisation of the integrators (bilinear | backward_diff | zoh)
#     integrator_method: bilinear
#     # apply the same low-pass to the chamber pressure so the delayed (acceleration, pressure) pair stays consistent
#     filter_pressure: true
#     # L, time delay of the TDC in samples [samples] (range 1 .. 1000)
#     delay_samples: 1
#     # source of u(t-L): measured chamber pressure or the controller's own past command (measured | commanded)
#     delayed_input: measured
#     # clamp of the desired dynamic pressure [Pa] (range 0.001 .. 1e+06)
#     output_limit: 5000.0
#     # bumpless enable/disable ramp [s] (range 0 .. 60)
#     ramp_time: 0.1
#     # |payload acceleration| that counts as diverging [m/s^2] (range 1e-06 .. 100)
#     divergence_accel: 0.1
#     # averaging time of the divergence detector (acceleration over divergence_accel, demand windup_margin from the measured pressure, or at output_limit); 0 disables it [s] (range 0 .. 10)
#     divergence_time: 0.05
#     # delayed_input commanded: the stored command stays within this of the measured pressure (anti-windup) [Pa] (range 0.001 .. 1e+06)
#     windup_margin: 500.0
#     # absolute static pressure P0 of mount fl: its chamber/pressure minus this is its dynamic pressure (pneutdc-launch --table sets it from the plant; 0: not given, the node does not configure) [Pa] (range 0 .. 2e+06)
#     static_pressure_fl: 0.0
#     # absolute static pressure P0 of mount fr: its chamber/pressure minus this is its dynamic pressure (pneutdc-launch --table sets it from the plant; 0: not given, the node does not configure) [Pa] (range 0 .. 2e+06)
#     static_pressure_fr: 0.0
#     # absolute static pressure P0 of mount rl: its chamber/pressure minus this is its dynamic pressure (pneutdc-launch --table sets it from the plant; 0: not given, the node does not configure) [Pa] (range 0 .. 2e+06)
#     static_pressure_rl: 0.0
#     # absolute static pressure P0 of mount rr: its chamber/pressure minus this is its dynamic pressure (pneutdc-launch --table sets it from the plant; 0: not given, the node does not configure) [Pa] (range 0 .. 2e+06)
#     static_pressure_rr: 0.0
#     # a mount channel missing for more than this many samples is stale: the modal TDCs trip off (valves to bias) and diagnostics say which topic [samples] (range 1 .. 1000)
#     stale_samples: 5
#     # a channel more than stale_samples behind is stale once the other channel has kept arriving this long without it (a pause of the whole machine does not count) [s] (range 0 .. 10)
#     stale_time: 0.05
#     # no input at all for this long (wall clock, once running): diagnostics ERROR [s] (range 0.001 .. 60)
#     input_timeout: 0.5
#     # largest accepted |payload acceleration|; beyond it a sample is rejected (PCB 393B05: +/-0.5 g) [m/s^2] (range 1e-06 .. 10000)
#     accel_range: 4.9
#     # largest accepted |dynamic chamber pressure|; beyond it a sample is rejected (PCB 106B at 43 mV/kPa: +/-5 V = +/-116 kPa) [Pa] (range 0.001 .. 1e+07)
#     pressure_range: 116000.0
#     # TDC on at start (otherwise switch on with the ~/enable service)
#     enabled: false
#     # what the payload accelerometer reads at rest on z, subtracted (REP-145 IMUs that report the specific force: 9.80665; seismic accelerometers: 0) [m/s^2] (range -20 .. 20)
#     accel_gravity: 0.0
#     # DC offset of the payload accelerometer, subtracted [m/s^2] (range -10 .. 10)
#     accel_offset: 0.0
#     # largest plausible mean of the payload acceleration over a quarter second; beyond it the input is refused with an ERROR (gravity not removed, a large offset) [m/s^2] (range 0.001 .. 100)
#     accel_dc_limit: 0.5
#     # frame_id expected on payload/accel ('' accepts any); others are rejected
#     payload_frame_id: payload
#     # what chamber/pressure carries: absolute pressure (sensor_msgs/FluidPressure) or gauge pressure (above the atmosphere) (absolute | gauge)
#     pressure_reference: absolute
#     # added to a gauge pressure to make it absolute [Pa] (range 50000 .. 120000)
#     atmospheric_pressure: 101325.0
#     # DC offset of the pressure sensor, subtracted [Pa] (range -100000 .. 100000)
#     pressure_offset: 0.0
#     # largest plausible mean of the dynamic chamber pressure over a quarter second; beyond it the input is refused with an ERROR (gauge and absolute pressure swapped, a wrong static_pressure) [Pa] (range 1 .. 1e+06)
#     pressure_dc_limit: 20000.0
#     # largest change of the chamber pressure from one sample to the next; a larger step (no valve can make it: a driver that switched between gauge and absolute pressure, a sensor re-zeroed) is rejected with an ERROR until the pressure is back [Pa] (range 1 .. 1e+06)
#     pressure_step_limit: 5000.0
#     # frame_id expected on chamber/pressure ('' accepts any); others are rejected
#     chamber_frame_id: chamber
#     # largest distance of a stamp from its sample time, in sample periods: inputs stamped this close to one sample pair; further off, they are rejected and reported [periods] (range 0 .. 0.5)
#     pair_tolerance: 0.4
#     # how much later chamber/pressure is stamped than payload/accel for the same sample (two drivers, a multiplexed ADC); subtracted before pairing [s] (range -0.1 .. 0.1)
#     pressure_stamp_offset: 0.0
#     # configure at start and activate once the inputs allow it (false: wait for a lifecycle manager to drive ~/change_state)
#     autostart: true
#     # activation needs every input flowing (false for a lockstep plant that starts only once the chain is active)
#     activation_requires_input: true

# Every node. Keep a '/**' section after the node sections: before them, it
# makes every -p lose to them (see the precedence above).
# '/**':
#   ros__parameters:
#     # control-loop sample rate [Hz] (range 10 .. 20000)
#     sample_rate: 1000.0
#     # absolute static chamber pressure P0 (the dynamic pressure of Eq. 2 is the absolute pressure minus P0); 0: the state estimator measures it over its first second [Pa] (range 0 .. 2e+06)
#     static_pressure: 351000.0
