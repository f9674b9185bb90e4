"""``pneutdc-launch`` drives the loop nodes' lifecycle, as a lab's lifecycle manager would.

The launcher starts the three loop nodes with ``autostart: false`` and takes them through
the standard ``~/change_state`` services: *configure* each, then *activate* each in the
order the data flows (state_estimator, tdc_controller, actuator_compensator), each as soon
as its inputs allow. An activation the node refuses is retried until ``timeout``; then the
launch fails with the node's own reason (its ``activation_refused`` on ``/diagnostics``).
When the launch ends, the chain is deactivated in the other order (the compensator first:
the valve goes to bias) before the processes get SIGINT.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import contextlib
import time
from typing import Any

from pneutdc_common.errors import PneutdcError

__all__ = [
    'CHAIN',
    'START_TIMEOUT',
    'ChainManager',
    'LifecycleError',
    'NodesManager',
    'RemoteChainManager',
]

#: Seconds a node may refuse to activate before the launcher says what it waits for.
QUIET_WAIT = 2.0
#: Seconds the node processes have to start and answer ``~/get_state``.
START_TIMEOUT = 60.0
#: Seconds one lifecycle question waits for its answer before it is asked again.
ASK_TIMEOUT = 2.0

#: The managed loop nodes, in the order the data flows through them.
CHAIN = ('state_estimator', 'tdc_controller', 'actuator_compensator')


class LifecycleError(PneutdcError):
    """A loop node could not be brought up (names the node and its reason)."""


class ChainManager:
    """A client of the loop nodes' lifecycle services, in the graph's domain.

    Parameters
    ----------
    domain_id : int or None
        ROS_DOMAIN_ID of the graph (None: the environment's).
    namespace : str
        The graph's namespace ('' for none).
    nodes : sequence of str
        The managed nodes that run (a subset of :data:`CHAIN`, in its order).
    """

    def __init__(self, domain_id: int | None, namespace: str, nodes: Sequence[str]) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from lifecycle_msgs.srv import ChangeState, GetState
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = rclpy.Context()
        if domain_id is None:
            rclpy.init(context=self.context)
        else:
            rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('pneutdc_launch_lifecycle', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
        self.names = {n: f'{ns}/{n}' for n in CHAIN if n in nodes}
        self._change = {
            n: self.node.create_client(ChangeState, f'{fq}/change_state')
            for n, fq in self.names.items()
        }
        self._get = {
            n: self.node.create_client(GetState, f'{fq}/get_state') for n, fq in self.names.items()
        }
        self.refused: dict[str, str] = {}
        #: (monotonic time received [s], node, fault) of each new fault a managed node
        #: reported on /diagnostics while active (a node reports within 0.1 s of a trip)
        self.trips: list[tuple[float, str, str]] = []
        self._faults: dict[str, str] = {}
        self._ns = ns
        self._enable: Any = None
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 50)

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            node = status.name.split(':')[0]
            for name, fq in self.names.items():
                if node == fq:
                    values = {kv.key: kv.value for kv in status.values}
                    reason = values.get('activation_refused', 'None')
                    if reason not in ('None', ''):
                        self.refused[name] = reason
                    if 'fault' in values:
                        self._note_fault(name, values['fault'], values.get('lifecycle'))

    def _note_fault(self, node: str, fault: str, lifecycle: str | None) -> None:
        fault = '' if fault in ('None', '') else fault
        if fault and fault != self._faults.get(node, '') and lifecycle in (None, 'active'):
            self.trips.append((time.monotonic(), node, fault))
        self._faults[node] = fault

    def spin(self, timeout: float) -> None:
        """Handle what has arrived (the nodes' /diagnostics), waiting up to ``timeout`` [s]."""
        self.executor.spin_once(timeout_sec=timeout)

    def _call(self, client: Any, request: Any, deadline: float) -> Any:
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                return None
            self.executor.spin_once(timeout_sec=0.05)
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() > deadline:
                client.remove_pending_request(future)  # a late answer is dropped
                return None
            self.executor.spin_once(timeout_sec=0.05)
        return future.result()

    def state(self, node: str, timeout: float = 5.0) -> str | None:
        """The node's lifecycle state ('inactive', ...; None if it does not answer)."""
        from lifecycle_msgs.srv import GetState

        answer = self._call(self._get[node], GetState.Request(), time.monotonic() + timeout)
        return None if answer is None else answer.current_state.label

    def transition(self, node: str, label: str, timeout: float = 5.0) -> bool | None:
        """Ask for a transition by label; its success (None if the node did not answer)."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        ids = {
            'configure': Transition.TRANSITION_CONFIGURE,
            'activate': Transition.TRANSITION_ACTIVATE,
            'deactivate': Transition.TRANSITION_DEACTIVATE,
        }
        request = ChangeState.Request()
        request.transition.id = ids[label]
        answer = self._call(self._change[node], request, time.monotonic() + timeout)
        return None if answer is None else bool(answer.success)

    def bring_up(self, timeout: float = 30.0, alive: Any = None, on_wait: Any = None) -> None:
        """:meth:`configure`, then :meth:`activate`."""
        self.configure(alive)
        self.activate(timeout, alive, on_wait)

    def configure(self, alive: Any = None) -> None:
        """Configure every node (inactive: the compensator answers every sample with bias).

        The processes have :data:`START_TIMEOUT` to start (importing rclpy, numpy and scipy
        takes seconds on a loaded machine) and answer.

        Parameters
        ----------
        alive : callable, optional
            ``alive() -> str | None``: a node process that died (the launch stops at once).

        Raises
        ------
        LifecycleError
            Naming the node that did not configure and why.
        """
        self._drive('configure', START_TIMEOUT, alive, None)

    def activate(self, timeout: float = 30.0, alive: Any = None, on_wait: Any = None) -> None:
        """Activate the nodes in data-flow order, each as soon as its inputs allow.

        Parameters
        ----------
        timeout : float
            Seconds the configured chain has to become active.
        alive : callable, optional
            As for :meth:`configure`.
        on_wait : callable, optional
            ``on_wait(node, reason)``, once per node, when it has said for
            :data:`QUIET_WAIT` seconds why it is not active yet (e.g.
            ``/payload/accel: no message yet``: the DAQ is not running).

        Raises
        ------
        LifecycleError
            Naming the node that did not come up and why.
        """
        self._drive('activate', timeout, alive, on_wait)

    def _drive(self, label: str, wait: float, alive: Any, on_wait: Any) -> None:
        told: set[str] = set()
        want = 'inactive' if label == 'configure' else 'active'
        deadline = time.monotonic() + wait
        for node in self.names:
            since = time.monotonic()  # this node's turn
            while True:
                dead = alive() if alive is not None else None
                if dead:
                    raise LifecycleError(f'{dead} exited before the chain was up')
                # each question is asked for ASK_TIMEOUT at most: an answer lost in DDS
                # (rclpy: "failed to send response (timeout)", the server had not yet
                # matched this client) is asked again instead of waited for to the deadline
                left = max(0.1, deadline - time.monotonic())
                state = self.state(node, min(ASK_TIMEOUT, left))
                if state == want or (label == 'configure' and state == 'active'):
                    break
                if state is not None and self.transition(node, label):
                    break
                waited = time.monotonic() - since
                if on_wait is not None and node in self.refused and node not in told:
                    if waited > QUIET_WAIT:  # a normal start-up takes a moment: say nothing
                        told.add(node)
                        on_wait(node, self.refused[node])
                if time.monotonic() > deadline:
                    reason = self.refused.get(node) or (
                        'no answer on ~/get_state' if state is None else f'still {state}'
                    )
                    raise LifecycleError(f'{node} did not {label} within {wait:g} s: {reason}')
                self._wait(0.2)

    def bring_down(self, timeout: float = 2.0) -> dict[str, bool | None]:
        """Deactivate the active nodes, the compensator first (the valve to bias)."""
        out: dict[str, bool | None] = {}
        for node in reversed(list(self.names)):
            if self.state(node, timeout) == 'active':
                out[node] = self.transition(node, 'deactivate', timeout)
        return out

    def enable(self, on: bool, timeout: float = 5.0) -> tuple[bool, str]:
        """The operator's explicit TDC on/off (``tdc_controller/enable``): (success, message)."""
        from std_srvs.srv import SetBool

        if self._enable is None:
            self._enable = self.node.create_client(SetBool, f'{self._ns}/tdc_controller/enable')
        answer = self._call(self._enable, SetBool.Request(data=on), time.monotonic() + timeout)
        if answer is None:
            return False, 'tdc_controller/enable: no answer'
        return bool(answer.success), str(answer.message)

    def _wait(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        """Leave the domain."""
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


class RemoteChainManager:
    """A :class:`ChainManager` in a process of its own on another host (network namespace).

    DDS in one process keeps to the network it first started in, so a launcher (or a test)
    that manages a chain on another host runs the manager there: ``ip netns exec NS python
    -m pneutdc_bringup.chain``, driven line by line over its stdin and stdout (the same
    methods as :class:`ChainManager`). The agent ends when its stdin closes.

    Parameters
    ----------
    domain_id, namespace, nodes
        As for :class:`ChainManager`.
    prefix : sequence of str
        Command prefix that runs a program on the chain's host (``ip netns exec NS``).
    env : mapping
        Environment of the agent (discovery range, transport, domain).
    """

    def __init__(
        self,
        domain_id: int | None,
        namespace: str,
        nodes: Sequence[str],
        prefix: Sequence[str],
        env: Mapping[str, str],
    ) -> None:
        import subprocess
        import sys

        cmd = [*prefix, sys.executable, '-m', 'pneutdc_bringup.chain']
        cmd += ['--nodes', ','.join(n for n in CHAIN if n in nodes), '--namespace', namespace]
        if domain_id is not None:
            cmd += ['--domain-id', str(domain_id)]
        self.proc = subprocess.Popen(
            cmd,
            env=dict(env),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
            start_new_session=True,
        )
        self.names = {n: n for n in CHAIN if n in nodes}
        #: The chain's trips are not passed back from the other host (unknown: None).
        self.trips: list[tuple[float, str, str]] | None = None

    def spin(self, timeout: float) -> None:
        """Nothing to handle here (the agent watches the chain): wait ``timeout`` [s]."""
        time.sleep(timeout)

    def _ask(self, line: str, wait: float, alive: Any = None, on_wait: Any = None) -> str:
        import select

        assert self.proc.stdin is not None and self.proc.stdout is not None
        try:
            self.proc.stdin.write(line + '\n')
            self.proc.stdin.flush()
        except BrokenPipeError:
            raise LifecycleError(f'the lifecycle manager exited ({self.proc.poll()})') from None
        deadline = time.monotonic() + wait
        while True:
            dead = alive() if alive is not None else None
            if dead:
                raise LifecycleError(f'{dead} exited before the chain was up')
            ready, _, _ = select.select([self.proc.stdout], [], [], 0.1)
            if ready:
                reply = self.proc.stdout.readline()
                if not reply:
                    raise LifecycleError(
                        f'the lifecycle manager exited ({self.proc.wait()}) during {line!r}'
                    )
                word, _, rest = reply.rstrip('\n').partition(' ')
                if word == 'waiting' and on_wait is not None:
                    node, _, reason = rest.partition(' ')
                    on_wait(node, reason)
                elif word == 'error':
                    raise LifecycleError(rest)
                elif word == 'ok':
                    return rest
            if time.monotonic() > deadline:
                raise LifecycleError(f'the lifecycle manager did not answer {line!r} in {wait} s')

    def configure(self, alive: Any = None) -> None:
        """As :meth:`ChainManager.configure`."""
        self._ask('configure', START_TIMEOUT + 10.0, alive)

    def activate(self, timeout: float = 30.0, alive: Any = None, on_wait: Any = None) -> None:
        """As :meth:`ChainManager.activate`."""
        self._ask(f'activate {timeout}', timeout + 10.0, alive, on_wait)

    def bring_down(self, timeout: float = 2.0) -> dict[str, bool | None]:
        """As :meth:`ChainManager.bring_down` (the answers are not passed back)."""
        if self.proc.poll() is None:
            self._ask(f'down {timeout}', 4 * timeout * len(self.names) + 5.0)
        return {}

    def enable(self, on: bool, timeout: float = 5.0) -> tuple[bool, str]:
        """As :meth:`ChainManager.enable`."""
        success, _, message = self._ask(f'enable {int(on)} {timeout}', timeout + 5.0).partition(
            ' '
        )
        return success == '1', message

    def close(self) -> None:
        """End the agent."""
        import subprocess

        if self.proc.stdin is not None:
            with contextlib.suppress(OSError):
                self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()


def agent(argv: Sequence[str] | None = None) -> int:
    """``python -m pneutdc_bringup.chain``: the :class:`RemoteChainManager` agent."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog='python -m pneutdc_bringup.chain')
    p.add_argument('--nodes', required=True)
    p.add_argument('--namespace', default='')
    p.add_argument('--domain-id', type=int)
    args = p.parse_args(argv)
    manager = ChainManager(args.domain_id, args.namespace, args.nodes.split(','))

    def say(text: str) -> None:
        print(text.replace('\n', ' '), flush=True)

    try:
        for line in sys.stdin:
            cmd, *rest = line.split()
            try:
                if cmd == 'configure':
                    manager.configure()
                    say('ok')
                elif cmd == 'activate':
                    manager.activate(float(rest[0]), on_wait=lambda n, r: say(f'waiting {n} {r}'))
                    say('ok')
                elif cmd == 'down':
                    manager.bring_down(float(rest[0]))
                    say('ok')
                elif cmd == 'enable':
                    success, message = manager.enable(rest[0] == '1', float(rest[1]))
                    say(f'ok {int(success)} {message}')
                else:
                    say(f'error unknown command {cmd!r}')
            except LifecycleError as exc:
                say(f'error {exc}')
    finally:
        manager.close()
    return 0


if __name__ == '__main__':  # pragma: no cover
    raise SystemExit(agent())


class NodesManager(ChainManager):
    """A :class:`ChainManager` of managed nodes given by their fully qualified names.

    For graphs whose loop nodes live in several namespaces (the four-mount table: one chain
    per ``mount_xx`` namespace, or the ``table_controller`` and four compensators). The
    nodes are configured, activated and deactivated in the order given, exactly as
    :class:`ChainManager` does for one chain.

    Parameters
    ----------
    domain_id : int or None
        ROS_DOMAIN_ID of the graph (None: the environment's).
    nodes : sequence of str
        Fully qualified names (``/mount_fl/state_estimator``), in data-flow order.
    """

    def __init__(self, domain_id: int | None, nodes: Sequence[str]) -> None:
        from lifecycle_msgs.srv import ChangeState, GetState

        super().__init__(domain_id, '', ())
        self.names = {n: n for n in nodes}
        client = self.node.create_client
        self._change = {n: client(ChangeState, f'{n}/change_state') for n in nodes}
        self._get = {n: client(GetState, f'{n}/get_state') for n in nodes}
