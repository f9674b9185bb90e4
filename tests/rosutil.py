"""Helpers for tests that start real ROS 2 node processes over loopback DDS.

Each test run gets its own ROS_DOMAIN_ID and localhost-only discovery, so runs on the same
machine (and a lab's live graph) do not see each other. Only 100 domain ids are used, so two
concurrent runs can still share one: run the nodes in a :func:`unique_namespace` too (every
pneutdc topic name is relative), and the graphs stay apart even then. Usage::

    env = ros_env(unique_domain_id())
    ns = unique_namespace('bridge')
    proc = start_node('pneutdc_plant.sensor_bridge_node', ['--ros-args', '-r', f'__ns:={ns}'],
                      env, log)
    try:
        ...
    finally:
        stop(proc)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import os
from pathlib import Path
import random
import signal
import subprocess
import sys
import time

__all__ = ['Client', 'ros_env', 'start_node', 'stop', 'unique_domain_id', 'unique_namespace']


def unique_domain_id(offset: int = 0) -> int:
    """A ROS_DOMAIN_ID no other pneutdc process on this machine holds (a file lock claims it).

    ``offset`` is accepted for compatibility; every call returns a new free id.
    """
    from pneutdc_common.ros.domain import pick_domain_id

    del offset
    return pick_domain_id()


def unique_namespace(prefix: str = 'pneutdc_test') -> str:
    """Absolute namespace unlikely to be used by any other graph, e.g. ``/bridge_4242_17``."""
    return f'/{prefix}_{os.getpid()}_{random.randrange(1_000_000)}'


def ros_env(domain_id: int, extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for node processes: the domain, localhost discovery, unbuffered output."""
    env = dict(os.environ)
    env.pop('ROS_LOCALHOST_ONLY', None)  # deprecated in Jazzy; conflicts with the range
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    if extra:
        env.update(extra)
    return env


def start_node(
    module: str, args: Sequence[str], env: Mapping[str, str], log_path: str | Path
) -> subprocess.Popen:
    """Start ``python -m module args...``; stdout and stderr go to ``log_path``."""
    log = open(log_path, 'w')
    proc = subprocess.Popen(
        [sys.executable, '-m', module, *args],
        env=dict(env),
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    proc.log_file = log  # type: ignore[attr-defined]
    proc.log_path = Path(log_path)  # type: ignore[attr-defined]
    return proc


def stop(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT the process, wait up to ``timeout`` s, then kill it; return its exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    log = getattr(proc, 'log_file', None)
    if log is not None:
        log.close()
    return proc.returncode


class Client:
    """rclpy in the test process, on its own context and domain: services, parameters."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(f'test_client_{os.getpid()}', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def wait(self, client, timeout: float = 30.0) -> None:
        t_end = time.monotonic() + timeout
        while not client.service_is_ready():
            self.ex.spin_once(timeout_sec=0.1)
            assert time.monotonic() < t_end, f'{client.srv_name} never appeared'

    def call(self, client, request, timeout: float = 10.0, ask_again: float | None = None):
        """Call and wait for the answer.

        ``ask_again`` [s]: send the request again after that long without an answer (for
        questions, never for commands). A server that has not yet matched the client's
        reply reader drops the reply (rmw_fastrtps waits 100 ms for it: "client will not
        receive response"); under load that was seen in CI, and one question then waited
        its whole timeout. The launcher asks its lifecycle questions the same way.
        """
        self.wait(client)
        future = client.call_async(request)
        t_end = time.monotonic() + timeout
        t_again = None if ask_again is None else time.monotonic() + ask_again
        while not future.done():
            self.ex.spin_once(timeout_sec=0.05)
            assert time.monotonic() < t_end, f'{client.srv_name} did not answer'
            if t_again is not None and time.monotonic() > t_again:
                client.remove_pending_request(future)
                future = client.call_async(request)
                t_again = time.monotonic() + ask_again
        return future.result()

    def client(self, srv_type, name: str):
        """One client per service name, kept."""
        key = (srv_type, name)
        cache = self.__dict__.setdefault('_clients', {})
        if key not in cache:
            cache[key] = self.node.create_client(srv_type, name)
        return cache[key]

    def get_parameters(self, node: str, names) -> dict:
        """The values of ``names`` on ``node`` (Python values; None when not set)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        answer = self.call(
            self.client(GetParameters, f'{node}/get_parameters'),
            GetParameters.Request(names=list(names)),
            ask_again=2.0,
        )
        return {n: parameter_value_to_python(v) for n, v in zip(names, answer.values, strict=True)}

    def change_state(self, node: str, transition: str) -> bool:
        """Trigger a lifecycle transition by its label ('configure', 'activate', ...)."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        ids = {
            'configure': Transition.TRANSITION_CONFIGURE,
            'activate': Transition.TRANSITION_ACTIVATE,
            'deactivate': Transition.TRANSITION_DEACTIVATE,
            'cleanup': Transition.TRANSITION_CLEANUP,
        }
        request = ChangeState.Request()
        request.transition.id = ids[transition]
        return self.call(self.client(ChangeState, f'{node}/change_state'), request).success

    def get_state(self, node: str) -> str:
        """The lifecycle state's label ('unconfigured', 'inactive', 'active', ...)."""
        from lifecycle_msgs.srv import GetState

        answer = self.call(
            self.client(GetState, f'{node}/get_state'), GetState.Request(), ask_again=2.0
        )
        return answer.current_state.label

    def enable(self, on: bool):
        from std_srvs.srv import SetBool

        cli = self.node.create_client(SetBool, '/tdc_controller/enable')
        return self.call(cli, SetBool.Request(data=on))

    def set_parameter(self, node: str, name: str, value):
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        pv = ParameterValue()
        if isinstance(value, bool):
            pv.type, pv.bool_value = ParameterType.PARAMETER_BOOL, value
        elif isinstance(value, int):
            pv.type, pv.integer_value = ParameterType.PARAMETER_INTEGER, value
        else:
            pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
        # Setting a parameter to a value is idempotent (the same value again: the same
        # state, the same refusal), so it is asked again when the reply was dropped: a
        # server that had not yet matched this client's reply reader dropped it, and the
        # test waited its whole timeout ("/actuator_compensator/set_parameters did not
        # answer", seen in CI under load).
        return self.call(
            self.client(SetParameters, f'/{node}/set_parameters'),
            SetParameters.Request(parameters=[Parameter(name=name, value=pv)]),
            ask_again=2.0,
        )

    def close(self) -> None:
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.ctx)
