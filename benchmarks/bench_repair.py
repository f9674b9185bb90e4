"""How long a 1 kHz loop topic stops after its reader stalled and lost samples (finding F7).

A writer run as every pneutdc node is run (``pneutdc_common.ros.spin.run``) publishes at
1 kHz with the loop QoS (reliable, keep last 5000); the reader is stopped (SIGSTOP) for 1 s,
``--stalls`` times per run, so its transport queue overflows and samples are lost. A
reliable reader delivers in order: after the thaw it waits for the repair, which waits for
the writer's next heartbeat. Per variant and transport, the longest wait between two
messages after each thaw: median, p90 and max over ``--repeats`` runs.

Variants: ``pneutdc`` (the shipped profile, heartbeat 20 ms) and ``fastdds-default`` (a
profile that sets Fast DDS's default heartbeat, 3 s). Transports: UDPv4 only (the loss is
certain: the reader's socket buffer overflows), and Fast DDS's default (shared memory first)
with ``--load`` busy processes (the shared-memory queue overflows only under load).

Prints its figures; asserts nothing. Usage:
``.venv/bin/python benchmarks/bench_repair.py [--repeats 5] [--stalls 3] [--load 3]``
"""

from __future__ import annotations

import argparse
from pathlib import Path
import subprocess
import sys
import tempfile

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests'))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'tests' / 'pneutdc_common'))

import repair_pair
from rosutil import ros_env

from pneutdc_common.ros.dds import PROFILE_VARIABLES
from pneutdc_common.ros.domain import pick_domain_id, release_domain_id

DEFAULT_HEARTBEAT = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <publisher profile_name="fastdds_default_heartbeat" is_default_profile="true">
    <times><heartbeatPeriod><sec>3</sec><nanosec>0</nanosec></heartbeatPeriod></times>
  </publisher>
</profiles>
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=5)
    ap.add_argument('--stalls', type=int, default=3)
    ap.add_argument('--load', type=int, default=3, help='busy processes for the SHM runs')
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        default = Path(tmp) / 'default.xml'
        default.write_text(DEFAULT_HEARTBEAT)
        print('| variant | transport | waits after a thaw [ms]: median | p90 | max | n |')
        print('|---|---|---|---|---|---|')
        for transport, load in (('UDPv4', 0), ('default (SHM)', a.load)):
            for variant, profile in (('pneutdc', None), ('fastdds-default', default)):
                waits: list[float] = []
                for r in range(a.repeats):
                    domain = pick_domain_id()
                    extra = {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'} if load == 0 else {}
                    env = ros_env(domain, extra)
                    for name in PROFILE_VARIABLES:
                        env.pop(name, None)
                    if profile is not None:
                        env[PROFILE_VARIABLES[0]] = str(profile)
                    hogs = [
                        subprocess.Popen([sys.executable, '-c', 'while True: pass'])
                        for _ in range(load)
                    ]
                    try:
                        waits += repair_pair.measure(env, a.stalls, Path(tmp) / f'{r}.json')
                    finally:
                        for h in hogs:
                            h.kill()
                            h.wait()
                        release_domain_id(domain)
                w = np.array(waits)
                print(
                    f'| {variant} | {transport}{f", {load} busy" if load else ""} | '
                    f'{np.median(w):.1f} | {np.percentile(w, 90):.1f} | {w.max():.1f} | '
                    f'{w.size} |',
                    flush=True,
                )
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
