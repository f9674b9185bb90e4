"""The live view on a running graph, and every topic of the recorded bag read by rosbags.

One lockstep graph (every node its own process, real DDS) runs 65 s of table time with the
recorder, while the ``transmissibility`` node runs in its streaming mode beside it (started
as its console script, as ``ros2 run`` would). The recorder records the live view's curves
topic too, and ``/diagnostics`` with the live view's status, so the test reads what was
published from the bag: the live band rms after 60 s of table time must agree with the
offline analysis of the same 60 s of the recording within 5 %. The same bag is then read
topic by topic, message by message, with rosbags' ``AnyReader`` and ``deserialize``.
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from pneutdc_analysis.graphvalues import default_config_path
from pneutdc_analysis.live import CURVE_ROWS
from pneutdc_analysis.transmissibility import analyse_bags
from pneutdc_bringup.launcher import LaunchSpec, experiment_overrides, graph_environment, launch
from pneutdc_common import topics
from pneutdc_common.ros.domain import pick_domain_id

pytestmark = [pytest.mark.ros, pytest.mark.slow]

GRAPH = ('plant_sim', 'state_estimator', 'tdc_controller', 'actuator_compensator', 'recorder')
#: Table seconds. The live view publishes every 10 s of table time from the first sample it
#: receives; it is started beside the graph and its subscriptions match when discovery is done,
#: which under load was 2.0 s of table time after the plant's start (CI). 65 s leaves room for
#: its 60-s report with a first sample up to 4 s late.
DURATION = 65.0
PERIOD = 10.0
TS = get_typestore(Stores.ROS2_JAZZY)


@pytest.fixture(scope='module')
def live_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('live')
    domain = pick_domain_id()
    recorded = ','.join(topics.LOOP_TOPICS)
    recorded += f',{topics.TRANSMISSIBILITY_CURVES}:std_msgs/msg/Float64MultiArray'
    spec = LaunchSpec(
        nodes=GRAPH,
        params_file=default_config_path(),
        overrides=experiment_overrides(
            'lockstep', DURATION, bag=tmp / 'bag', extra={'recorder': {'topics': recorded}}
        ),
        domain_id=domain,
        log_dir=tmp / 'logs',
    )
    log = open(tmp / 'live.log', 'w')
    script = Path(sys.executable).parent / 'transmissibility'
    live = subprocess.Popen(
        [str(script), '--ros-args', '-p', 'mode:=stream', '-p', f'publish_period:={PERIOD}'],
        env=graph_environment(domain),
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        status, graph = launch(spec, timeout=600)
    finally:
        live.send_signal(2)
        try:
            live.wait(timeout=15)
        except subprocess.TimeoutExpired:
            live.kill()
        log.close()
    assert status == 0, {n: graph.log(n)[-1500:] for n in spec.nodes}
    assert live.returncode in (0, -2), (tmp / 'live.log').read_text()[-2000:]
    return tmp / 'bag'


def _messages(bag: Path, topic: str):
    with AnyReader([bag], default_typestore=TS) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, t, raw in reader.messages(connections=conns):
            yield t, reader.deserialize(raw, conn.msgtype)


def test_live_band_rms_after_60_s_agrees_with_the_offline_analysis(live_run, tmp_path):
    # Must show: while the graph runs the live view publishes; after 60 s of table time its
    # band rms is the offline analysis of the same samples of the recording (within 5 %).
    status = []
    for _, msg in _messages(live_run, '/diagnostics'):
        for st in msg.status:
            if st.name.endswith('live transmissibility'):
                status.append({kv.key: kv.value for kv in st.values})
    assert len(status) >= 5, status
    last = [s for s in status if abs(float(s['last_stamp_s']) - float(s['first_stamp_s'])
            - (60.0 - 0.001)) < 1e-6]  # fmt: skip
    assert len(last) == 1, [(s['first_stamp_s'], s['last_stamp_s']) for s in status]
    live = last[0]
    first = float(live['first_stamp_s'])
    assert int(live['dropped_samples']) == 0 and live['tdc'] == 'on'
    offline = analyse_bags(
        None, live_run, tmp_path, start=f'@{first}', end=f'@{first + 60.0}', plots=False
    )
    assert offline['data_quality']['active']['samples'] == int(live['samples']) == 60_000
    assert int(live['averages']) == offline['active']['averages']
    for key in ('rms_1.6-10Hz', 'rms_1.6-100Hz'):
        assert float(live[key]) == pytest.approx(offline['active'][key], rel=0.05), key
    # the running estimate improves on no estimate at all: TDC's isolation is what it shows
    assert float(live['rms_1.6-10Hz']) < 0.5
    # the curves topic: four labelled rows, |T| of the last publication
    curves = [m for _, m in _messages(live_run, '/' + topics.TRANSMISSIBILITY_CURVES)]
    assert len(curves) == len(status) - sum(1 for s in status if s['averages'] == '0')
    arr = curves[-1]
    assert arr.layout.dim[0].label == ','.join(CURVE_ROWS)
    rows = np.asarray(arr.data).reshape(arr.layout.dim[0].size, arr.layout.dim[1].size)
    band = (rows[0] >= 1.6) & (rows[0] <= 10.0)
    assert np.sqrt(np.mean(rows[1][band] ** 2)) == pytest.approx(float(status[-1]['rms_1.6-10Hz']))


def test_every_topic_of_the_recorded_bag_deserializes_with_rosbags(live_run):
    # Must show: other tools read every topic (rosbags failed on the named vectors before).
    with AnyReader([live_run], default_typestore=TS) as reader:
        counts: dict[str, int] = {}
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == '/payload/state_estimate':
                assert list(msg.name) == list(topics.STATE_NAMES)
                assert msg.velocity.size == msg.effort.size == msg.position.size
        topic_list = {c.topic for c in reader.connections}
    n = int(DURATION * 1000)
    for name in ('/base/accel', '/payload/accel', '/chamber/pressure', '/payload/state_estimate',
                 '/tdc/pressure_demand'):  # fmt: skip
        assert counts[name] == n, name
    assert counts['/tdc/active'] >= 1 and counts['/diagnostics'] > 0
    assert set(counts) == topic_list  # every topic that has messages was read
