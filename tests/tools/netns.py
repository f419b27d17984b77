"""Bring `lo` up, then exec a command: the inside of a loopback-only network namespace.

    unshare -n python -m tests.tools.netns CMD [ARGS...]

A new network namespace has only `lo`, and it is down; this sets it up with one ioctl (no
iproute2 needed) and replaces itself with CMD, so nothing in CMD can reach past 127.0.0.0/8.
"""

from __future__ import annotations

import fcntl
import os
import socket
import struct
import sys

SIOCGIFFLAGS = 0x8913
SIOCSIFFLAGS = 0x8914
IFF_UP = 0x1


def loopback_up() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        request = struct.pack("16sH14x", b"lo", 0)
        flags = struct.unpack("16sH14x", fcntl.ioctl(s, SIOCGIFFLAGS, request))[1]
        fcntl.ioctl(s, SIOCSIFFLAGS, struct.pack("16sH14x", b"lo", flags | IFF_UP))


def main(argv: list[str]) -> int:
    if not argv:
        print("usage: python -m tests.tools.netns CMD [ARGS...]", file=sys.stderr)
        return 2
    loopback_up()
    os.execvp(argv[0], argv)
    return 127  # not reached


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
