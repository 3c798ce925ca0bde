"""The harness <-> policy-process wire format (docs/lerobot_policy.md).

Standard library only: the policy server imports this file from its own
Python (lerobot's venv), without the rest of the package.

One message is

    uint32 big-endian  n, the length of the header
    n bytes            the header: a UTF-8 JSON object; its "blobs" list names
                       the raw byte blocks that follow, in order:
                       {"name": "observation.images.agentview",
                        "shape": [H, W, 3], "dtype": "uint8", "nbytes": H*W*3}
    sum(nbytes) bytes  the blobs, back to back

A header over MAX_HEADER, a blob over MAX_BLOB, a header that is not a JSON
object or a blob list that does not add up is a WireError: the reader never
trusts a length it was sent.
"""

from __future__ import annotations

import argparse
import json
import socket
import struct
import time

VERSION = 1
MAX_HEADER = 1 << 20          # 1 MiB of JSON
MAX_BLOB = 64 << 20           # 64 MiB: a 4K RGB frame fits


class WireError(RuntimeError):
    """The peer sent something that is not a message of this format."""


class WireClosed(WireError):
    """The peer closed the connection (a process that exited, crashed)."""


class WireTimeout(WireError):
    """No whole message came before the deadline."""


def send_message(sock: socket.socket, header: dict, blobs: dict[str, tuple] | None = None,
                 timeout: float | None = None) -> None:
    """Send `header` and `blobs` {name: (bytes, shape, dtype)}."""
    blobs = blobs or {}
    header = dict(header, blobs=[{"name": name, "shape": list(shape), "dtype": dtype,
                                  "nbytes": len(data)}
                                 for name, (data, shape, dtype) in blobs.items()])
    text = json.dumps(header).encode()
    sock.settimeout(timeout)
    try:
        sock.sendall(struct.pack("!I", len(text)) + text
                     + b"".join(data for data, _, _ in blobs.values()))
    except socket.timeout:
        raise WireTimeout(f"the peer took no message within {timeout:g} s") from None
    except OSError as e:   # a broken pipe: the peer is gone
        raise WireClosed(f"the connection broke while sending ({e})") from None


def recv_message(sock: socket.socket, deadline: float | None = None) -> tuple[dict, dict[str, bytes]]:
    """(header, {blob name: bytes}) of the next message, before `deadline`
    (time.monotonic()) if one is given."""
    (size,) = struct.unpack("!I", _read(sock, 4, deadline))
    if size > MAX_HEADER:
        raise WireError(f"a header of {size} bytes, over the {MAX_HEADER}-byte limit")
    try:
        header = json.loads(_read(sock, size, deadline).decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise WireError(f"the header is not JSON ({e})") from None
    if not isinstance(header, dict) or not isinstance(header.get("blobs", []), list):
        raise WireError(f"the header is not an object with a blobs list: {str(header)[:200]}")
    blobs = {}
    for blob in header.get("blobs", []):
        n = blob.get("nbytes") if isinstance(blob, dict) else None
        if not isinstance(n, int) or not 0 <= n <= MAX_BLOB or not isinstance(blob.get("name"), str):
            raise WireError(f"a blob entry that is not {{name, nbytes <= {MAX_BLOB}}}: {blob!r}"[:300])
        blobs[blob["name"]] = _read(sock, n, deadline)
    return header, blobs


def _read(sock: socket.socket, n: int, deadline: float | None) -> bytes:
    chunks, left = [], n
    while left:
        if deadline is not None:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise WireTimeout("no whole message before the deadline")
            sock.settimeout(remaining)
        else:
            sock.settimeout(None)
        try:
            chunk = sock.recv(min(left, 1 << 20))
        except socket.timeout:
            raise WireTimeout("no whole message before the deadline") from None
        except OSError as e:
            raise WireClosed(f"the connection broke ({e})") from None
        if not chunk:
            raise WireClosed("the peer closed the connection")
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def server_arguments(argv=None) -> argparse.Namespace:
    """A policy server's command line, as PolicyProcess starts it:
    --checkpoint PATH --socket SOCK [--device cpu] [--space S] [--fps F]."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--socket", required=True)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--space", default="")
    parser.add_argument("--fps", type=float, default=0.0)
    return parser.parse_args(argv)
