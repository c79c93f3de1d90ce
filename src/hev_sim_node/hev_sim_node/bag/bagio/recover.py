"""Recovery of a bag whose writer was killed: :func:`recover_bag` writes a complete bag from
the complete records of an mcap file or the committed messages of a sqlite3 file."""

from __future__ import annotations

import os
import shutil
import sqlite3
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.rosbag2.storage_mcap import decompress as _mcap_decompress
from rosbags.rosbag2.storage_mcap import get_qos as _mcap_qos

from .common import NAMESPACE_KEY, BagReadError, Storage, _one_line, jazzy_typestore
from .reader import TopicInfo, _infer_namespace, _storage_files
from .writer import BagWriterSession

__all__ = ['recover_bag']


def _u16(b: memoryview, o: int) -> int:
    return int.from_bytes(b[o:o + 2], 'little')


def _u32(b: memoryview, o: int) -> int:
    return int.from_bytes(b[o:o + 4], 'little')


def _u64(b: memoryview, o: int) -> int:
    return int.from_bytes(b[o:o + 8], 'little')


def _string(b: memoryview, o: int) -> tuple[str, int]:
    n = _u32(b, o)
    if o + 4 + n > len(b):
        raise ValueError('string beyond its record')
    return bytes(b[o + 4:o + 4 + n]).decode(), o + 4 + n


def _records(buf: memoryview, pos: int) -> Iterator[tuple[int, memoryview]]:
    """MCAP records from ``pos`` up to the end or the first incomplete record."""
    end = len(buf)
    while pos + 9 <= end:
        op = buf[pos]
        size = _u64(buf, pos + 1)
        start = pos + 9
        if start + size > end:
            return
        yield op, buf[start:start + size]
        pos = start + size


@dataclass
class _Scan:
    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    channels: dict[int, tuple[str, int, bytes]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)


def _scan_records(records: Iterator[tuple[int, memoryview]], scan: _Scan, top: bool) -> None:
    for op, body in records:
        try:
            if op == 0x03:
                sid = _u16(body, 0)
                name, o = _string(body, 2)
                enc, o = _string(body, o)
                n = _u32(body, o)
                scan.schemas[sid] = (name, enc, bytes(body[o + 4:o + 4 + n]).decode())
            elif op == 0x04:
                cid = _u16(body, 0)
                sid = _u16(body, 2)
                topic, o = _string(body, 4)
                _enc, o = _string(body, o)
                n = _u32(body, o)
                scan.channels[cid] = (topic, sid, bytes(body[o + 4:o + 4 + n]))
            elif op == 0x05:
                scan.messages.append((_u16(body, 0), _u64(body, 6), bytes(body[22:])))
            elif op == 0x06 and top:
                o = 24
                usize = _u64(body, 16)
                crc = _u32(body, o)
                compression, o = _string(body, o + 4)
                csize = _u64(body, o)
                data = bytes(body[o + 8:o + 8 + csize])
                if len(data) != csize:
                    return
                raw = _mcap_decompress(data, compression, usize, crc)
                _scan_records(_records(memoryview(raw), 0), scan, top=False)
            elif op == 0x02:
                return
        except (ValueError, ReaderError, UnicodeDecodeError):
            return  # a damaged record: keep what came before


def _recover_mcap(file: Path) -> tuple[list[tuple[str, str, str, tuple[Qos, ...]]],
                                        list[tuple[str, int, bytes]]]:
    buf = memoryview(file.read_bytes())
    if bytes(buf[:8]) != b'\x89MCAP0\r\n':
        what = 'is empty' if not len(buf) else 'does not start with the MCAP magic'
        raise BagReadError(
            f'{str(file)!r} {what}: nothing to recover (was the writer killed before its '
            'first flush?)'
        )
    scan = _Scan()
    _scan_records(_records(buf, 8), scan, top=True)
    topics = []
    topic_of: dict[int, str] = {}
    for cid, (topic, sid, meta) in sorted(scan.channels.items()):
        name, enc, data = scan.schemas.get(sid, ('', '', ''))
        try:
            qos = tuple(_mcap_qos(meta))
        except Exception:  # noqa: BLE001 - QoS metadata is optional
            qos = ()
        topics.append((topic, name, data if enc == 'ros2msg' else '', qos))
        topic_of[cid] = topic
    msgs = [(topic_of[cid], stamp, data) for cid, stamp, data in scan.messages if cid in topic_of]
    return topics, msgs


def _recover_db3(file: Path) -> tuple[list[tuple[str, str, str, tuple[Qos, ...]]],
                                       list[tuple[str, int, bytes]]]:
    with tempfile.TemporaryDirectory(prefix='hev_recover_') as tmp:
        copy = Path(tmp) / file.name
        for p in file.parent.iterdir():  # the db3 and its journal (rolled back on open)
            if p.name == file.name or p.name.startswith(file.name + '-'):
                shutil.copy2(p, Path(tmp) / p.name)
        con = sqlite3.connect(copy)
        try:
            con.execute('SELECT count(*) FROM messages').fetchone()
        except sqlite3.Error as exc:
            raise BagReadError(f'{str(file)!r}: cannot recover: {_one_line(exc)}') from None
        finally:
            con.close()
        try:
            with Reader(copy) as reader:
                topics = [
                    (c.topic, c.msgtype, '', tuple(getattr(c.ext, 'offered_qos_profiles', ())))
                    for c in reader.connections
                ]
                msgs = [(c.topic, int(s), bytes(d)) for c, s, d in reader.messages()]
        except Exception as exc:  # noqa: BLE001
            raise BagReadError(f'{str(file)!r}: cannot recover: {_one_line(exc)}') from None
    return topics, msgs


def recover_bag(
    src: str | os.PathLike[str], dst: str | os.PathLike[str], *, overwrite: bool = False
) -> dict[str, int]:
    """Write a complete bag at ``dst`` from what the storage file of ``src`` holds.

    For a bag whose writer was killed (no ``metadata.yaml``; mcap without footer; sqlite3
    with a hot journal). ``src`` is left untouched. MCAP: every complete record up to the
    first incomplete one is kept. sqlite3: every committed message (a copy of the file is
    opened, which rolls an open transaction back). Topics whose type is not in the Jazzy
    type store are left out. Returns the counts per topic written to ``dst``.

    Raises:
        BagReadError: ``src`` missing, no single .mcap/.db3 file in it, or no complete
            message in it (``dst`` is then not created).
        BagWriteError: ``dst`` exists (and ``overwrite`` is False).
    """
    path = Path(src)
    if not path.exists():
        raise BagReadError(f'bag {str(path)!r}: no such file or directory')
    if path.is_dir():
        files = _storage_files(path)
        if len(files) != 1:
            raise BagReadError(
                f'{str(path)!r}: expected one .mcap or .db3 file, found '
                f'{", ".join(f.name for f in files) or "none"}'
            )
        file = files[0]
    else:
        file = path
    if file.suffix == '.mcap':
        topics, msgs = _recover_mcap(file)
        storage = Storage.MCAP
    elif file.suffix == '.db3':
        topics, msgs = _recover_db3(file)
        storage = Storage.SQLITE3
    else:
        raise BagReadError(f'{str(file)!r} is not a .mcap or .db3 file')
    ts = jazzy_typestore()
    names = [t for t in topics if t[1] in ts.types]
    known = {t[0] for t in names}
    if not any(m[0] in known for m in msgs):
        raise BagReadError(
            f'{str(file)!r} holds no complete message: nothing to recover (was the writer '
            'killed before its first flush?)'
        )
    ns = _infer_namespace({}, {t[0]: TopicInfo(t[0], t[1], 0, '') for t in names})
    custom = {NAMESPACE_KEY: ns} if ns else {}
    with BagWriterSession(dst, storage=storage, overwrite=overwrite, custom_data=custom) as out:
        for topic, msgtype, _msgdef, qos in names:
            out.add_topic(topic, msgtype, offered_qos=qos)
        for topic, stamp, data in sorted(msgs, key=lambda m: m[1]):
            if out.has_topic(topic):
                out.write(topic, data, stamp)
    return out.counts
