"""rosbag2 bags of the HEV node graph: writing, reading, recovering (ROS-free; rosbags only).

Writing (:class:`BagWriterSession`) wraps ``rosbags.rosbag2.Writer(path, version=9,
storage_plugin=...)`` with the type store pinned to ``get_typestore(Stores.ROS2_JAZZY)``, so
``metadata.yaml`` (and the storage file) carry the Jazzy type names and type hashes
(``RIHS01_...``) that ``ros2 bag`` on Jazzy expects. Messages are raw CDR bytes (what an rclpy
``raw=True`` subscription hands over), time stamps are in ns::

    with BagWriterSession('out/bags/run_1', storage='mcap') as bag:
        bag.add_topic('/hev/state', 'std_msgs/msg/Float64MultiArray')
        bag.write('/hev/state', record_cdr(state), timestamp_ns)
        bag.flush()                       # bound what a crash can lose (see below)

Reading (:func:`read_bag`) returns a :class:`BagRun`: per topic the time stamps, the decoded
records (via :mod:`hev_msgs_py`) and the values as numpy arrays, the message counts and the
time range. Every failure is a :class:`BagReadError` (a ``ValueError``) with a one-line
message: path missing, not a bag, empty bag, truncated or corrupt storage, missing topic, a
topic carrying another schema label (except ``command``: a controller's undecodable messages,
which the plant rejected and counted, are left out and counted in
:attr:`TopicRun.undecodable`). Bags from any machine work (``ros2 bag record`` on
Jazzy, mcap or sqlite3 storage, chunk compression); :func:`iter_messages` and
:func:`bag_info` give the raw messages and the summary (the replay node uses them).

Flushing and crash recovery (what rosbags 0.11.9 does, and what :meth:`BagWriterSession.flush`
adds):

* sqlite3: rosbags' ``Sqlite3Writer`` uses Python's ``sqlite3`` with its implicit
  transactions: the first INSERT opens a transaction that stays open until ``close()``
  commits it. A writer killed before ``close()`` therefore loses *every* message (the journal
  rolls the transaction back). ``flush()`` commits the open transaction (rollback journal,
  ``synchronous=FULL``: the commit is on disk when it returns), so a killed writer loses
  only what was written since the last flush. ``metadata.yaml`` is still missing after a
  kill (rosbags writes it in ``close()``); :func:`recover_bag` rebuilds a complete bag
  (``ros2 bag reindex`` would do the same on a machine with rosbag2).
* mcap: rosbags' ``McapWriter`` keeps the current chunk in memory until it exceeds 1 MiB and
  writes the summary, the statistics and the footer only in ``close()``. A writer killed
  before ``close()`` leaves a file without footer (no reader opens it, rosbags says "File end
  magic is invalid") and loses the pending chunk. ``flush()`` closes the pending chunk
  (``McapWriter.close_chunk()``), flushes the file and ``fsync``\\ s it, so the file holds
  every message up to the last flush as complete chunks. To read such a bag, run
  :func:`recover_bag` (``python -m hev_sim_node.bag.bagio recover <bag> <new bag>``), which
  scans the records up to the first incomplete one and writes a complete bag; with the
  upstream tools: ``mcap recover in.mcap -o out.mcap`` then ``ros2 bag reindex``.

The package holds one module per concern; every name of ``__all__`` is importable from
``hev_sim_node.bag.bagio`` itself: :mod:`~hev_sim_node.bag.bagio.common` (type names, errors,
storage, the type store), :mod:`~hev_sim_node.bag.bagio.cdr` (records to CDR),
:mod:`~hev_sim_node.bag.bagio.writer`, :mod:`~hev_sim_node.bag.bagio.reader` (raw messages, the
summary), :mod:`~hev_sim_node.bag.bagio.decoded` (:func:`read_bag`),
:mod:`~hev_sim_node.bag.bagio.recover` and :mod:`~hev_sim_node.bag.bagio.cli`.
"""

from __future__ import annotations

from .cdr import record_cdr, value_cdr
from .cli import main
from .common import (
    BAG_VERSION,
    BOOL,
    CLOCK,
    FLOAT64,
    FLOAT64_MULTI_ARRAY,
    NAMESPACE_KEY,
    BagReadError,
    BagWriteError,
    Storage,
    jazzy_typestore,
)
from .decoded import LENIENT_TOPICS, BagRun, TopicRun, read_bag
from .reader import BagInfo, RawMessage, TopicInfo, bag_info, iter_messages
from .recover import recover_bag
from .writer import BagWriterSession

__all__ = [
    'FLOAT64_MULTI_ARRAY',
    'FLOAT64',
    'BOOL',
    'CLOCK',
    'NAMESPACE_KEY',
    'BAG_VERSION',
    'Storage',
    'BagWriteError',
    'BagReadError',
    'BagWriterSession',
    'RawMessage',
    'TopicInfo',
    'BagInfo',
    'TopicRun',
    'BagRun',
    'LENIENT_TOPICS',
    'jazzy_typestore',
    'record_cdr',
    'value_cdr',
    'bag_info',
    'iter_messages',
    'read_bag',
    'recover_bag',
    'main',
]
