"""python-can's `udp_multicast` bus, one multicast group per socket: the CAN
bus between `showharness double piper` and `showharness run`, two processes
on one machine (python-can's `virtual` bus stays inside one process).

python-can binds every udp_multicast socket to the same port on any address,
and Linux then hands each socket the datagrams of every group joined on the
machine: the two arms of a rig would hear each other. With IP_MULTICAST_ALL
off, a socket hears its own group only. Frames a bus sends still come back
to it (the group loops back), as on a CAN bus with receive-own-messages.
"""

from __future__ import annotations

import socket
import sys

import can
import can.interfaces
import can.util
from can.interfaces.udp_multicast import UdpMulticastBus

INTERFACE = "udp_multicast_group"
# Linux's socket option number (Python's socket module does not name it).
IP_MULTICAST_ALL = getattr(socket, "IP_MULTICAST_ALL", 49)


class GroupBus(UdpMulticastBus):
    def __init__(self, channel: str = UdpMulticastBus.DEFAULT_GROUP_IPv4, **kwargs):
        super().__init__(channel, **kwargs)
        if sys.platform.startswith("linux"):
            sock = self._multicast._socket
            level = socket.IPPROTO_IP if sock.family == socket.AF_INET else socket.IPPROTO_IPV6
            option = IP_MULTICAST_ALL if level == socket.IPPROTO_IP else 29  # IPV6_MULTICAST_ALL
            try:
                sock.setsockopt(level, option, 0)
            except OSError as error:
                self.shutdown()
                raise can.CanInitializationError(f"cannot keep to group {channel}: {error}") from None


def register() -> None:
    """Make `interface: udp_multicast_group` known to python-can in this
    process: piper_sdk opens its buses through can.interface.Bus, which looks
    the name up in these two tables (an installed plugin's entry point would
    land in both; this needs no reinstall)."""
    can.interfaces.BACKENDS.setdefault(INTERFACE, (__name__, "GroupBus"))
    if INTERFACE not in can.util.VALID_INTERFACES:
        can.util.VALID_INTERFACES = can.util.VALID_INTERFACES | {INTERFACE}
