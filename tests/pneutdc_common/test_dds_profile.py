"""pneutdc's Fast DDS profile: a loop topic that lost samples is repaired at once.

Real rclpy and Fast DDS, two processes over UDP on loopback. A reliable reader delivers in
order, so after a loss nothing newer arrives until the writer's next heartbeat repairs it
(finding F7 in docs/design.md). The reader is stopped for 1 s three times while the writer
publishes at 1 kHz: its UDP socket buffer overflows each time, so samples are lost for sure.
With the writer run as every pneutdc node is run (``pneutdc_common.ros.spin.run``, which
loads the shipped profile: a heartbeat every 20 ms), the samples flow again within
100 ms of each thaw. With Fast DDS's default heartbeat (3 s) the reader waited 8-262 ms
after a thaw here (2 of 6 runs under 100 ms), so three stalls find it with ~96 % odds.
"""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
import repair_pair
from rosutil import ros_env

from pneutdc_common.errors import ConfigurationError
from pneutdc_common.ros.dds import PROFILE, PROFILE_VARIABLES, use_profile
from pneutdc_common.ros.domain import pick_domain_id, release_domain_id

NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'


def test_the_shipped_profile_sets_a_20_ms_heartbeat_on_the_default_writer():
    root = ET.parse(PROFILE).getroot()
    (writer,) = [p for p in root if p.get('is_default_profile') == 'true']
    assert writer.tag == f'{NS}publisher'
    period = writer.find(f'{NS}times/{NS}heartbeatPeriod')
    assert int(period.find(f'{NS}sec').text) == 0
    assert int(period.find(f'{NS}nanosec').text) == 20_000_000


def test_a_profile_of_the_users_own_is_left_alone_and_other_rmws_untouched(tmp_path):
    own = tmp_path / 'dds.xml'
    own.write_text(PROFILE.read_text())
    env = {PROFILE_VARIABLES[1]: str(own)}
    assert use_profile(env) == str(own) and PROFILE_VARIABLES[0] not in env
    env = {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    assert use_profile(env) is None and env == {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}
    env = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp', PROFILE_VARIABLES[0]: ''}
    assert use_profile(env) == str(PROFILE) == env[PROFILE_VARIABLES[0]]


def test_a_profile_file_that_does_not_exist_is_refused_in_one_line_exit_2(tmp_path):
    # Fast DDS itself would log an XML error and run on its defaults: the setting ignored
    missing = tmp_path / 'no_such_profile.xml'
    env = {**os.environ, PROFILE_VARIABLES[0]: str(missing)}
    done = subprocess.run(
        [sys.executable, '-m', 'pneutdc_controller.tdc_controller_node'],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and str(missing) in lines[0] and PROFILE_VARIABLES[0] in lines[0]
    with pytest.raises(ConfigurationError, match='no such file'):
        use_profile({PROFILE_VARIABLES[1]: str(missing)})


@pytest.mark.ros
@pytest.mark.slow
def test_a_loop_topic_flows_again_within_100_ms_after_its_reader_stalled(tmp_path):
    domain = pick_domain_id()
    env = ros_env(domain, {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'})
    for name in PROFILE_VARIABLES:
        env.pop(name, None)  # the writer chooses: pneutdc's run() loads the shipped profile
    try:
        gaps = repair_pair.measure(env, 3, tmp_path / 'got.json')
    finally:
        release_domain_id(domain)
    print(f'longest wait after each thaw: {[round(g, 1) for g in gaps]} ms')
    assert max(gaps) < 100.0, f'the reader waited {max(gaps):.0f} ms after a thaw (limit 100)'
