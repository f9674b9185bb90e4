"""rosbag2 bags of pneutdc runs: crash-tolerant writing, repair and fast reading.

ROS-free (rosbags and numpy only). One concern per module, as rosbags' own ``rosbag2``
package is laid out:

=======================  =====================================================================
:mod:`.writer`           :class:`BagWriter`: the recorder's writer for raw CDR bytes
:mod:`.storage_mcap`     MCAP back end that flushes, scanner, in-place repair
:mod:`.storage_sqlite3`  sqlite3 back end that commits on flush, hot-journal roll-back, reading
:mod:`.metadata`         a bag's files and ``metadata.yaml``
:mod:`.reader`           :func:`read_series`, :func:`list_topics`
:mod:`.recovery`         :func:`recover`, :func:`recover_with_report`
:mod:`.cdr`              vectorised CDR decoding of the fixed-layout messages
=======================  =====================================================================

Pairing two streams (:func:`pneutdc_analysis.alignment.align`) is signal handling and lives
with the analysis, not here.

Why a writer and reader of our own on top of rosbags
----------------------------------------------------
*Flush.* rosbags' ``Writer`` keeps up to 1 MiB of an MCAP chunk in memory and writes the
summary and footer only in ``close()``; its sqlite3 writer commits only in ``close()``. A
recorder killed with SIGKILL (or a node that dies with the machine) would lose the whole
record. The back ends here reach the disk every ``flush_period`` (recorder default 1 s):
after ``kill -9`` of the recorder, everything flushed is readable
(``tests/pneutdc_analysis/test_bags.py``; ``benchmarks/bench_faults.py`` measured 175 ms of
data lost before the kill with ``flush_period`` 0.2 s).

*Recovery.* A bag whose writer died has no MCAP footer, no ``metadata.yaml`` or an sqlite3
hot journal. :func:`read_series` reads such a bag directly up to its last intact record,
with a :class:`BagRecoveredWarning`; :func:`recover` repairs it on disk so that any rosbag2
reader (``ros2 bag``, rosbags' ``AnyReader``) opens it.

*Speed.* The analysis needs one number per message of a few fixed layouts. Decoding them
with numpy gathers from one buffer, instead of one deserialised message object per message,
gave (``benchmarks/bench_bag_read.py``, 130 s at 1 kHz, 2026-12-12): 845 000 messages/s
reading every topic of an MCAP bag (359 000 with sqlite3), and 372 000 messages/s for the
whole analysis (read, align, H1, band rms, 1/3 octave). rosbags' ``AnyReader`` with its
deserialiser reads about 120 000-130 000 messages/s here.
"""

from pneutdc_analysis.bags.reader import (
    BagRecoveredWarning,
    Series,
    TopicInfo,
    list_topics,
    read_series,
)
from pneutdc_analysis.bags.recovery import RecoveryReport, recover, recover_with_report
from pneutdc_analysis.bags.writer import STORAGES, BagWriter, QosSpec, TopicSpec, jazzy_typestore

__all__ = [
    'STORAGES',
    'BagRecoveredWarning',
    'BagWriter',
    'QosSpec',
    'RecoveryReport',
    'Series',
    'TopicInfo',
    'TopicSpec',
    'jazzy_typestore',
    'list_topics',
    'read_series',
    'recover',
    'recover_with_report',
]
