"""SIGINT/SIGTERM handling shared by the nodes that must close files cleanly."""

from __future__ import annotations

import signal
from types import FrameType

__all__ = ['StopRequest']


class StopRequest:
    """Signal handler that records the signal; the node's spin loop polls :attr:`requested`."""

    def __init__(self) -> None:
        self.signal_name = ''

    def __call__(self, signum: int, _frame: FrameType | None) -> None:
        self.signal_name = signal.Signals(signum).name

    @property
    def requested(self) -> bool:
        return bool(self.signal_name)
