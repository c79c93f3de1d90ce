"""rosbag2 bags of the HEV node graph: writing, reading, recovering (ROS-free; rosbags only).

The command line ``python -m hev_sim_node.bag.bagio {info,recover}`` (:func:`main`).
"""

from __future__ import annotations

import argparse
import io
import sys
from collections.abc import Sequence

from .common import BagReadError, BagWriteError
from .reader import bag_info
from .recover import recover_bag

__all__ = ['main']


def main(argv: Sequence[str] | None = None) -> int:
    """``info <bag>``: counts, time range, types; ``recover <bag> <new bag>``."""
    parser = argparse.ArgumentParser(prog='python -m hev_sim_node.bag.bagio', description=__doc__
                                     and __doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='cmd', required=True)
    p_info = sub.add_parser('info', help='topics, types, hashes, counts and time range')
    p_info.add_argument('bag')
    p_rec = sub.add_parser('recover', help='rebuild a complete bag from a killed writer')
    p_rec.add_argument('bag')
    p_rec.add_argument('out')
    p_rec.add_argument('--overwrite', action='store_true')
    ns = parser.parse_args(argv)
    out = io.StringIO()
    try:
        if ns.cmd == 'info':
            info = bag_info(ns.bag)
            out.write(f'bag {info.path} ({info.storage}, {info.ros_distro or "?"}), '
                      f'namespace {info.namespace or "?"}: {info.message_count} messages')
            if info.start_ns is not None and info.end_ns is not None:
                out.write(f', {info.start_ns} .. {info.end_ns} ns '
                          f'({(info.end_ns - info.start_ns) * 1e-9:.3f} s)')
            out.write('\n')
            for t in info.topics.values():
                out.write(f'  {t.name}: {t.count} x {t.msgtype} {t.type_hash}\n')
        else:
            counts = recover_bag(ns.bag, ns.out, overwrite=ns.overwrite)
            out.write(f'recovered {sum(counts.values())} messages into {ns.out}\n')
            for name, n in counts.items():
                out.write(f'  {name}: {n}\n')
    except (BagReadError, BagWriteError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    sys.stdout.write(out.getvalue())
    return 0
