"""What the recorder records: the control-loop topics, their types, and its parameters.

ROS-free, so the YAML generator and the analysis use the same table as the recorder node.
"""

from __future__ import annotations

from pneutdc_common.paramspec import ParamSpec
from pneutdc_common.topics import LOOP_TOPICS

__all__ = ['LOOP_TOPICS', 'RECORDER_PARAMETERS', 'parse_topic_list']


S = ParamSpec

#: Parameters of the ``recorder`` node.
RECORDER_PARAMETERS: tuple[ParamSpec, ...] = (
    S(
        'path',
        '',
        "bag directory to create (must not exist); '' = runs/bag-<time>",
        read_only=True,
    ),
    S('storage', 'mcap', 'rosbag2 storage plugin', choices=('mcap', 'sqlite3'), read_only=True),
    S(
        'topics',
        ','.join(LOOP_TOPICS),
        'comma-separated topics to record; an entry "name:pkg/msg/Type" adds a topic of '
        'another type',
        read_only=True,
    ),
    S(
        'flush_period',
        1.0,
        'seconds between flushes to disk: a crash loses at most this much',
        's',
        0.01,
        60.0,
        read_only=True,
    ),
    S(
        'min_free_bytes',
        50e6,
        'refuse to start with less free disk space than this',
        'B',
        0.0,
        1e15,
        read_only=True,
    ),
    S(
        'queue_depth',
        10000,
        'subscription queue of the recorder (reliable): room to absorb a slow disk',
        'messages',
        1.0,
        1e6,
        read_only=True,
    ),
)


def parse_topic_list(text: str) -> dict[str, str]:
    """``'a,b:pkg/msg/T'`` -> ``{'a': LOOP_TOPICS['a'], 'b': 'pkg/msg/T'}``.

    Raises
    ------
    ValueError
        For a topic without a known type.

    Examples
    --------
    >>> parse_topic_list('valve/command, /x:std_msgs/msg/Bool')
    {'valve/command': 'std_msgs/msg/Float64', '/x': 'std_msgs/msg/Bool'}
    """
    out: dict[str, str] = {}
    for item in (t.strip() for t in text.split(',')):
        if not item:
            continue
        name, _, msgtype = item.partition(':')
        if not msgtype:
            msgtype = LOOP_TOPICS.get(name, '')
            if not msgtype:
                raise ValueError(
                    f'recorder: topic {name!r} has no known type; write it as {name}:pkg/msg/Type'
                )
        out[name] = msgtype
    return out
