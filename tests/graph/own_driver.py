"""A lab's own table driver, as a lab would write it (for tests/graph/test_own_driver.py).

Nothing of pneutdc is used here: its own physics (a mass on an air spring whose chamber
pressure a proportional valve drives through a tube: a first-order valve-tube-chamber with a
transport delay), its own floor motion, its own topics, frames and conventions:

* ``/lab/imu_table`` and ``/lab/imu_floor``: sensor_msgs/Imu with best-effort QoS
  (``qos_profile_sensor_data``), the specific force as REP-145 says (+9.80665 m/s^2 on z at
  rest), frames ``table_imu`` and ``floor_imu``;
* ``/lab/chamber_gauge``: sensor_msgs/FluidPressure, *gauge* pressure [Pa], frame
  ``chamber_sensor``, stamped 0.3 ms after the accelerometer sample of the same instant;
* ``/lab/valve_volts``: std_msgs/Float64, the valve voltage it applies from the next tick.

It runs on its own 1 kHz wall clock (stamps are its scheduled sample times) and writes its
own log (floor and table acceleration per sample, the valve voltage) to ``--log``.

``--schedule 14:gravity_off,18:none,...`` changes, at those seconds of its own clock, what
it publishes, as a driver reconfigured under the controller's feet would: ``gravity_off``
(the IMU stops reporting gravity), ``absolute`` (absolute instead of gauge pressure),
``frame`` (the IMU's frame_id changes), ``skew`` (the pressure stamped 0.5 ms later still),
``none`` (back to normal). The wall time [ns] of every change is in the log.

    python tests/graph/own_driver.py --log driver.npz --seconds 50
"""

from __future__ import annotations

import argparse
from collections import deque
import math
import time

import numpy as np
import rclpy
import rclpy.executors
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import FluidPressure, Imu
from std_msgs.msg import Float64

G = 9.80665
ATM = 101325.0
FS = 1000.0
#: What ``--schedule`` can change (see the module docstring).
CHANGES = ('none', 'gravity_off', 'absolute', 'frame', 'skew')


class Table:
    """87 kg on an air spring (k = 21.7 kN/m, c = 287 N s/m, Ap = 25 cm^2), valve 27 kPa/(V s)."""

    def __init__(self, seed: int = 7, seconds: float = 60.0) -> None:
        self.m, self.c, self.k, self.area = 87.0, 287.0, 21662.0, 2.518e-3
        self.gain, self.pole, self.delay = 2.718e4, 0.1045, 11
        self.p_abs0 = 3.51e5  # absolute static chamber pressure
        self.x = self.v = self.p = 0.0
        self.valve = deque([0.0] * self.delay)
        rng = np.random.default_rng(seed)
        n = int(seconds * FS) + 1
        # floor velocity: white noise band-passed 0.5-100 Hz in the frequency domain, 30 um/s
        spec = np.fft.rfft(rng.standard_normal(n))
        f = np.fft.rfftfreq(n, 1 / FS)
        spec[(f < 0.5) | (f > 100.0)] = 0.0
        vel = np.fft.irfft(spec, n)
        vel *= 30e-6 / vel.std()
        self.floor_v = vel
        self.floor_a = np.gradient(vel, 1 / FS)
        self.floor_x = np.cumsum(vel) / FS
        self.step_n = 0

    def step(self, volts: float) -> None:
        """One millisecond with ``volts`` on the valve (bias 2.5 V holds the pressure)."""
        h = 1 / FS
        self.valve.append(volts - 2.5)
        u = self.valve.popleft()
        self.p += h * (-self.pole * self.p + self.gain * u)
        i = min(self.step_n, self.floor_x.size - 1)
        rel_x, rel_v = self.x - self.floor_x[i], self.v - self.floor_v[i]
        a = (-self.c * rel_v - self.k * rel_x + self.area * self.p) / self.m
        self.v += h * a
        self.x += h * self.v
        self.step_n += 1
        self.accel = a

    @property
    def floor_accel(self) -> float:
        return float(self.floor_a[min(self.step_n, self.floor_a.size - 1)])


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument('--log', required=True)
    p.add_argument('--seconds', type=float, default=60.0)
    p.add_argument('--gravity', type=float, default=G, help='what the IMU reads at rest on z')
    p.add_argument('--gauge', type=int, default=1, help='1: gauge pressure, 0: absolute')
    p.add_argument('--skew', type=float, default=0.3e-3, help='pressure stamp offset [s]')
    p.add_argument('--frame', default='table_imu')
    p.add_argument('--schedule', default='', help='T:CHANGE,... (see the module docstring)')
    args = p.parse_args()
    schedule = {}
    for item in filter(None, args.schedule.split(',')):
        at, change = item.split(':')
        if change not in CHANGES:
            p.error(f'--schedule: unknown change {change!r}')
        schedule[int(round(float(at) * FS))] = change
    changes = []
    fault = 'none'
    rclpy.init()
    node = rclpy.create_node('lab_table_driver')
    imu_pub = node.create_publisher(Imu, '/lab/imu_table', qos_profile_sensor_data)
    floor_pub = node.create_publisher(Imu, '/lab/imu_floor', qos_profile_sensor_data)
    press_pub = node.create_publisher(FluidPressure, '/lab/chamber_gauge', qos_profile_sensor_data)
    volts = [2.5]
    node.create_subscription(
        Float64, '/lab/valve_volts', lambda m: volts.__setitem__(0, m.data), 10
    )
    table = Table(seconds=args.seconds + 5)
    n = int(args.seconds * FS)
    log = np.zeros((n, 3))
    table.accel = 0.0
    # one executor for the whole run (rclpy.spin_once(node) builds one per call: a third of
    # a CPU at 1 kHz here)
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    t0 = time.time_ns()
    start = time.monotonic_ns()
    print(f'started {t0}', flush=True)
    try:
        for k in range(n):
            due = start + k * 1_000_000
            while True:
                left = due - time.monotonic_ns()
                if left <= 0:
                    break
                executor.spin_once(timeout_sec=left / 1e9)
            executor.spin_once(timeout_sec=0.0)
            if k in schedule:
                fault = schedule[k]
                changes.append((time.time_ns(), CHANGES.index(fault)))
                print(f'change {fault} at {changes[-1][0]}', flush=True)
            if k:
                table.step(volts[0] if math.isfinite(volts[0]) else 2.5)
            stamp = t0 + k * 1_000_000
            for pub, accel, frame in (
                (imu_pub, table.accel, 'imu_elsewhere' if fault == 'frame' else args.frame),
                (floor_pub, table.floor_accel, 'floor_imu'),
            ):
                msg = Imu()
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                msg.header.frame_id = frame
                gravity = 0.0 if fault == 'gravity_off' else args.gravity
                msg.linear_acceleration.z = accel + gravity
                pub.publish(msg)
            pm = FluidPressure()
            ps = stamp + int((args.skew + (0.5e-3 if fault == 'skew' else 0.0)) * 1e9)
            pm.header.stamp.sec, pm.header.stamp.nanosec = divmod(ps, 1_000_000_000)
            pm.header.frame_id = 'chamber_sensor'
            gauge = args.gauge and fault != 'absolute'
            pm.fluid_pressure = table.p_abs0 + table.p - (ATM if gauge else 0.0)
            press_pub.publish(pm)
            log[k] = (table.floor_accel, table.accel, volts[0])
    except KeyboardInterrupt:
        n = k
    np.savez(
        args.log,
        floor=log[:n, 0],
        table=log[:n, 1],
        volts=log[:n, 2],
        fs=FS,
        changes=np.array(changes, dtype=np.int64).reshape(-1, 2),
        change_names=np.array(CHANGES),
    )
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
