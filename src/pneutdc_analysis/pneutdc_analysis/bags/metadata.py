"""A bag on disk: its files, its metadata.yaml, and what it says about its topics.

Used by the reader and the recovery (:mod:`.reader`, :mod:`.recovery`): :func:`resolve`
finds the storage files of a bag directory or a single ``.mcap``/``.db3`` file,
:func:`write_metadata` writes a rosbag2 version 9 ``metadata.yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from io import StringIO
import os
from pathlib import Path, PurePath
import re
import shutil
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from pneutdc_analysis.bags import storage_mcap as bag_mcap
from pneutdc_analysis.bags.writer import STORAGES, QosSpec
from pneutdc_common.errors import RecordError

__all__ = [
    'RECOVERED_KEY',
    'BagFiles',
    'footer_ok',
    'hash_from_schema',
    'load_yaml',
    'mcap_status',
    'metadata_topics',
    'natural_key',
    'parse_qos_safe',
    'qos_specs',
    'resolve',
    'write_metadata',
]

RECOVERED_KEY = 'pneutdc_recovered'


@dataclass
class BagFiles:
    """The files of a bag and its metadata.yaml (if any)."""

    path: Path
    storage: str
    files: list[Path]
    metadata: dict[str, Any] | None
    compression_mode: str = ''

    @property
    def is_dir(self) -> bool:
        """True for a bag directory (False for a single storage file)."""
        return self.path.is_dir()

    @property
    def recovered_note(self) -> str:
        """What :func:`~pneutdc_analysis.bags.recover` noted in metadata.yaml ('' if never)."""
        custom = (self.metadata or {}).get('custom_data') or {}
        return str(custom.get(RECOVERED_KEY, '')) if isinstance(custom, dict) else ''


def natural_key(p: Path) -> tuple[Any, ...]:
    """Sort key that orders ``bag_2.mcap`` before ``bag_10.mcap``."""
    return tuple(int(x) if x.isdigit() else x for x in re.split(r'(\d+)', p.name))


def load_yaml(path: Path) -> Any:
    """Parse a YAML file of a bag; RecordError naming the bag for an unreadable file."""
    try:
        return YAML(typ='safe').load(path.read_text('utf-8'))
    except (OSError, UnicodeDecodeError) as err:
        msg = f'bag {path.parent}: cannot read {path.name}: {err}'
        raise RecordError(msg) from err
    except YAMLError as err:
        msg = f'bag {path.parent}: {path.name} is not valid YAML: {err}'
        raise RecordError(msg) from err


def resolve(path: str | os.PathLike[str]) -> BagFiles:
    """The storage files and metadata of a bag directory or a single .mcap/.db3 file."""
    p = Path(path)
    if not p.exists():
        msg = f'bag {p}: does not exist'
        raise RecordError(msg)
    if p.is_file():
        kinds = {'.mcap': 'mcap', '.db3': 'sqlite3'}
        if p.suffix not in kinds:
            msg = f'bag {p}: not a bag directory, .mcap or .db3 file'
            raise RecordError(msg)
        return BagFiles(p, kinds[p.suffix], [p], None)
    meta_path = p / 'metadata.yaml'
    if meta_path.exists():
        doc = load_yaml(meta_path)
        info = doc.get('rosbag2_bagfile_information') if isinstance(doc, dict) else None
        if not isinstance(info, dict):
            msg = f'bag {p}: metadata.yaml has no rosbag2_bagfile_information section'
            raise RecordError(msg)
        storage = info.get('storage_identifier')
        if storage not in STORAGES:
            msg = f'bag {p}: metadata.yaml names storage {storage!r}; supported: mcap, sqlite3'
            raise RecordError(msg)
        names = info.get('relative_file_paths') or []
        files = [p / PurePath(str(x)).name for x in names]
        if missing := [f.name for f in files if not f.exists()]:
            msg = f'bag {p}: files listed in metadata.yaml are missing: {", ".join(missing)}'
            raise RecordError(msg)
        if not files:
            msg = f'bag {p}: metadata.yaml lists no storage files'
            raise RecordError(msg)
        mode = str(info.get('compression_mode') or '').lower()
        return BagFiles(p, storage, files, info, '' if mode == 'none' else mode)
    mcaps = sorted(p.glob('*.mcap'), key=natural_key)
    dbs = sorted(p.glob('*.db3'), key=natural_key)
    if mcaps and dbs:
        msg = f'bag {p}: no metadata.yaml, and both .mcap and .db3 files; cannot tell the bag'
        raise RecordError(msg)
    if not (mcaps or dbs):
        present = ', '.join(sorted(x.name for x in p.iterdir())) or 'nothing'
        msg = f'bag {p}: no metadata.yaml and no .mcap or .db3 file (found: {present})'
        raise RecordError(msg)
    return BagFiles(p, 'mcap' if mcaps else 'sqlite3', mcaps or dbs, None)


def metadata_topics(bag: BagFiles) -> dict[str, dict[str, Any]]:
    """Topic name -> topic_metadata (+ message_count) from metadata.yaml."""
    out: dict[str, dict[str, Any]] = {}
    for item in (bag.metadata or {}).get('topics_with_message_count') or []:
        try:
            meta = dict(item['topic_metadata'])
            meta['message_count'] = int(item.get('message_count', 0))
            out[str(meta['name'])] = meta
        except (KeyError, TypeError, ValueError):
            continue
    return out


def qos_specs(raw: Any) -> tuple[QosSpec, ...]:
    """QoS specs from an offered_qos_profiles entry (YAML string or list); () if unreadable."""
    try:
        return tuple(QosSpec.from_rosbags(q) for q in parse_qos(raw or []))
    except Exception:
        return ()


def hash_from_schema(schema: bag_mcap.SchemaInfo) -> str:
    """RIHS01 hash computed from an embedded ros2msg definition ('' if impossible)."""
    if schema.encoding != 'ros2msg' or not schema.data:
        return ''
    try:
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(schema.data.decode('utf-8'), schema.name))
        return str(store.hash_rihs01(schema.name))
    except Exception:
        return ''


def mcap_status(bag: BagFiles, scan: bag_mcap.McapScan, strict: bool) -> str:
    """'' for a complete file, a recovery note for a file whose writer died; raise if corrupt."""
    name = scan.path.name
    if scan.footer_ok and scan.data_end_found and not scan.problem:
        return ''
    intact = f'{scan.message_count} intact messages'
    if scan.footer_ok:
        text = (
            f'bag {bag.path}: file {name} is corrupt although its writer closed it: '
            f'{scan.problem}; {intact} precede it'
        )
        if strict:
            msg = f'{text}; recover(..., drop_corrupt=True) keeps only those'
            raise RecordError(msg)
        return text
    if scan.problem:
        return (
            f'file {name} has no MCAP summary/footer (its writer did not close it): read the '
            f'{intact}; dropped an incomplete tail of {scan.dropped_bytes} bytes ({scan.problem})'
        )
    return (
        f'file {name} has no MCAP summary/footer (its writer did not close it): read the '
        f'{intact}; nothing was cut off'
    )


def footer_ok(file: Path) -> bool:
    """True when an MCAP file ends with a footer and the closing magic."""
    try:
        with file.open('rb') as f:
            f.seek(0, os.SEEK_END)
            if f.tell() < 8 + 37:
                return False
            f.seek(-37, os.SEEK_END)
            tail = f.read(37)
    except OSError:
        return False
    return tail[0] == bag_mcap.OP_FOOTER and tail[-8:] == bag_mcap.MAGIC


def write_metadata(
    bag: BagFiles,
    topics: Mapping[str, Mapping[str, Any]],
    files: list[dict[str, Any]],
    total: int,
    start: int,
    end: int,
    custom: dict[str, str],
) -> None:
    """Write a version-9 metadata.yaml like rosbags' Writer (atomically)."""
    start = start if total else 0
    duration = max(0, end - start) if total else 0
    info = {
        'version': 9,
        'storage_identifier': bag.storage,
        'relative_file_paths': [f['path'] for f in files],
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': total,
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': name,
                    'type': t['type'],
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': dump_qos_v9(parse_qos_safe(t['qos'])),
                    'type_description_hash': t['hash'],
                },
                'message_count': int(t['count']),
            }
            for name, t in sorted(topics.items())
        ],
        'compression_format': str((bag.metadata or {}).get('compression_format') or ''),
        'compression_mode': str((bag.metadata or {}).get('compression_mode') or ''),
        'files': files,
        'custom_data': {str(k): str(v) for k, v in custom.items()},
        'ros_distro': str((bag.metadata or {}).get('ros_distro') or 'rosbags'),
    }
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    text = StringIO()
    yaml.dump({'rosbag2_bagfile_information': info}, text)
    meta = bag.path / 'metadata.yaml'
    tmp = bag.path / 'metadata.yaml.tmp'
    try:
        if meta.exists():
            shutil.copy2(meta, bag.path / 'metadata.yaml.bak')
        tmp.write_text(text.getvalue(), 'utf-8')
        tmp.replace(meta)
    except OSError as err:
        msg = f'bag {bag.path}: cannot write metadata.yaml: {err}'
        raise RecordError(msg) from err


def parse_qos_safe(raw: Any) -> list[Qos]:
    """QoS profiles from metadata text; an empty list for text rosbags cannot parse."""
    try:
        return parse_qos(raw or [])
    except Exception:
        return []
