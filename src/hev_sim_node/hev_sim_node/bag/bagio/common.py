"""What every part of :mod:`hev_sim_node.bag.bagio` shares: message type names, the bag
version, the errors, the storage plugins and the Jazzy type store."""

from __future__ import annotations

from collections.abc import Mapping
from enum import Enum
from functools import lru_cache
from types import MappingProxyType
from typing import Any, Literal

from rosbags.rosbag2 import StoragePlugin
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from hev_msgs_py.schemas import PLANNED_TRAJECTORY, PLANT_STATE, POWERTRAIN_COMMAND, Schema

from ...errors import HevModelError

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
    'jazzy_typestore',
]

FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
CLOCK = 'rosgraph_msgs/msg/Clock'

NAMESPACE_KEY = 'hev_namespace'
"""``custom_data`` key under which the recorder stores the recorded namespace."""

BAG_VERSION: Literal[9] = 9
"""rosbag2 metadata version written (Jazzy writes 9)."""

_SCHEMA_OF_TOPIC: Mapping[str, Schema[Any]] = MappingProxyType(
    {'state': PLANT_STATE, 'command': POWERTRAIN_COMMAND, 'plan': PLANNED_TRAJECTORY}
)
"""Schema carried by the Float64MultiArray topics of :data:`hev_msgs_py.topics.TABLE`,
by the last token of the topic name."""

_BAG_FILE_SUFFIXES = ('.mcap', '.db3')
_BAG_DIR_EXTRAS = ('-journal', '-wal', '-shm', '.zstd')
_BAG_DIR_NAMES = ('metadata.yaml', 'metadata.yaml.tmp', 'recorder_counts.json')


class BagWriteError(HevModelError, ValueError):
    """A bag cannot be written: the path exists, a topic is unknown or added twice, ..."""


class BagReadError(HevModelError, ValueError):
    """A bag cannot be read; the one-line message names the path and what is wrong."""


class Storage(Enum):
    """Storage plugin of a bag."""

    MCAP = 'mcap'
    SQLITE3 = 'sqlite3'

    @classmethod
    def parse(cls, value: Storage | str) -> Storage:
        """``value`` as a Storage (``'mcap'`` or ``'sqlite3'``), else :class:`BagWriteError`."""
        if isinstance(value, Storage):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            raise BagWriteError(
                f"storage {value!r}: must be 'mcap' or 'sqlite3'"
            ) from None

    @property
    def plugin(self) -> StoragePlugin:
        """The rosbags storage plugin."""
        return StoragePlugin.MCAP if self is Storage.MCAP else StoragePlugin.SQLITE3


@lru_cache(maxsize=1)
def jazzy_typestore() -> Typestore:
    """The rosbags type store of ROS 2 Jazzy (one shared instance; do not register into it)."""
    return get_typestore(Stores.ROS2_JAZZY)


def _one_line(text: object) -> str:
    return ' '.join(str(text).split())
