"""By default a node receives only on localhost: every UDP socket it reads is bound to
127.0.0.1, none to 0.0.0.0 or a network interface, and it has no TCP socket (domain 89).

A socket "reads" when a datagram sent to it is taken off its queue; Fast DDS also keeps
send-only UDP sockets on ephemeral ports (bound to 0.0.0.0 and the interfaces), whose queue
keeps what is sent to them: they receive nothing. Linux only (/proc).
"""

from __future__ import annotations

import os
import socket
import subprocess
import time
from pathlib import Path

import pytest

from hev_msgs_py.domains import run_domain

from conftest import ROOT, sourced_env
from faultkit import executable, stop_process

PROFILE = ROOT / 'config' / 'fastdds_localhost.xml'
DOMAIN = run_domain(89)


def _sockets(pid: int) -> dict[str, list[tuple[str, int, int, str]]]:
    """(ip, port, rx_queue bytes, inode) of the process's sockets, by protocol."""
    inodes = set()
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            link = os.readlink(f'/proc/{pid}/fd/{fd}')
        except OSError:
            continue
        if link.startswith('socket:['):
            inodes.add(link[8:-1])
    out: dict[str, list[tuple[str, int, int, str]]] = {}
    for proto in ('udp', 'tcp', 'udp6', 'tcp6'):
        rows = []
        for line in Path(f'/proc/net/{proto}').read_text().splitlines()[1:]:
            f = line.split()
            if f[9] not in inodes:
                continue
            addr, port = f[1].split(':')
            raw = bytes.fromhex(addr)
            ip = ('.'.join(map(str, raw[::-1])) if len(raw) == 4
                  else socket.inet_ntop(socket.AF_INET6, b''.join(
                      raw[i:i + 4][::-1] for i in range(0, 16, 4))))
            rows.append((ip, int(port, 16), int(f[4].split(':')[1], 16), f[9]))
        out[proto] = rows
    return out


def _wait(cond, what: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            pytest.fail(f'timed out after {timeout_s} s waiting for {what}')
        time.sleep(0.05)


def test_env_script_selects_the_localhost_profile(tmp_path):
    env = sourced_env()
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(PROFILE) and PROFILE.is_file()
    widened = subprocess.run(
        ['bash', '-c', f'export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET; . "{ROOT}/scripts/env.sh"'
         ' && echo "profile=${FASTRTPS_DEFAULT_PROFILES_FILE:-none}"'],
        env={**env}, capture_output=True, text=True, timeout=60, check=True)
    assert 'profile=none' in widened.stdout             # widened: the profile is dropped


@pytest.mark.skipif(not Path('/proc/net/udp').exists(), reason='needs Linux /proc')
def test_node_receives_only_on_localhost(tmp_path):
    env = {**sourced_env(), 'ROS_DOMAIN_ID': str(DOMAIN), 'ROS_LOG_DIR': str(tmp_path / 'log'),
           'PYTHONUNBUFFERED': '1'}
    log = tmp_path / 'plant.log'
    # the plant waits for subscribers before it starts: a participant that stays up
    with log.open('w') as out:
        plant = subprocess.Popen([str(executable('hev_sim_node', 'plant')), '--ros-args',
                                  '-p', 'route:=japan_10_15', '-p', 'namespace:=/net',
                                  '-p', 'min_subscribers:=1', '-p', 'start_timeout_s:=60.0'],
                                 env=env, stdout=out, stderr=subprocess.STDOUT,
                                 start_new_session=True)
    try:
        # its log line 'plant: route ...' comes after every endpoint (and socket) is made
        _wait(lambda: 'plant: route' in log.read_text() or plant.poll() is not None,
              'the plant to create its endpoints')
        socks = _sockets(plant.pid)
        assert plant.poll() is None
        assert socks['tcp'] == [] and socks['tcp6'] == []
        udp = socks['udp'] + socks['udp6']
        assert udp, socks
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for ip, port, _, _ in socks['udp']:
            sender.sendto(b'not rtps', ('127.0.0.1' if ip in ('0.0.0.0', '127.0.0.1') else ip,
                                        port))
        sender.close()
        # a socket that reads has the datagram taken off its queue by its receive thread,
        # one that never reads keeps it. Wait until the participant's own unicast receive
        # sockets (the domain's ports 7400 + 250 * DOMAIN + 10 ... + 249) have read theirs
        base = 7400 + 250 * DOMAIN
        unicast = {inode for _, port, _, inode in socks['udp'] if base + 10 <= port < base + 250}
        assert unicast, socks

        def after_now() -> dict[str, tuple[str, int, int]]:
            return {inode: (ip, port, q) for ip, port, q, inode in _sockets(plant.pid)['udp']}
        _wait(lambda: all(after_now().get(i, ('', 0, 0))[2] == 0 for i in unicast),
              "the participant's unicast sockets to read the datagrams")
        after = after_now()
        reading = [(ip, port) for ip, port, q in after.values() if q == 0]
        assert reading, after                            # discovery and data sockets
        assert all(ip == '127.0.0.1' for ip, _ in reading), after
        assert all(ip == '::1' for ip, _, _, _ in socks['udp6']), socks['udp6']
    finally:
        stop_process(plant)
