"""Raw message I/O of :mod:`protocol` on file descriptors (with optional deadlines) or binary streams.

:class:`FdReader` is the buffered fast path of both sides; the ``_read_*`` / ``write_all_fd``
helpers move exact byte counts. Only stdlib + numpy (the sandboxed child loads this module as
``_clo_runtime.protocol_io``, without the ``clo`` package).
"""
from __future__ import annotations

import math
import os
import select
import time
from typing import BinaryIO, Union

import numpy as np

from .protocol_codec import (ALIGN, DEFAULT_MAX_SIZE, JOIN_LIMIT, PREFIX_SIZE, ChannelClosed,
                             ChannelTimeout, build_arrays, parse_header, parse_prefix)

Stream = Union[int, BinaryIO]

def _wait(fd: int, events: int, deadline: float | None, poller=None) -> None:
    """Block until ``fd`` is ready for ``events`` (or hung up); ``None`` waits forever."""
    if poller is None:
        poller = select.poll()
        poller.register(fd, events | select.POLLHUP | select.POLLERR)
    while True:
        if deadline is None:
            timeout_ms = None
        else:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise ChannelTimeout("deadline passed")
            timeout_ms = max(1, math.ceil(remaining * 1000))
        if poller.poll(timeout_ms):
            return


def write_all_fd(fd: int, buffers: list, deadline: float | None) -> None:
    total = 0
    for b in buffers:
        total += len(b) if type(b) is bytes else b.nbytes
    if total <= JOIN_LIMIT:
        views = [b"".join(buffers)]
    else:
        views = [b if type(b) is memoryview else memoryview(b) for b in buffers]
    while views:
        try:
            n = os.writev(fd, views[:1024])
        except BlockingIOError:
            _wait(fd, select.POLLOUT, deadline)
            continue
        except (BrokenPipeError, ConnectionResetError):
            raise ChannelClosed("channel closed by the other side") from None
        if n == total:
            return
        total -= n
        while n and views:
            first = views[0]
            size = len(first) if type(first) is bytes else first.nbytes
            if n >= size:
                n -= size
                views.pop(0)
            else:
                views[0] = memoryview(first)[n:]
                n = 0
        if views and deadline is not None:
            _wait(fd, select.POLLOUT, deadline)


def _read_into_fd(fd: int, view: memoryview, deadline: float | None, poller=None) -> None:
    got = 0
    n_total = view.nbytes
    while got < n_total:
        if deadline is not None:
            _wait(fd, select.POLLIN, deadline, poller)
        try:
            n = os.readv(fd, [view[got:]])
        except BlockingIOError:
            _wait(fd, select.POLLIN, deadline, poller)
            continue
        if n == 0:
            raise ChannelClosed("channel closed by the other side"
                                + (" in the middle of a message" if got else ""))
        got += n


def _read_into_stream(stream: BinaryIO, view: memoryview) -> None:
    got = 0
    while got < view.nbytes:
        if hasattr(stream, "readinto"):
            n = stream.readinto(view[got:])
        else:
            data = stream.read(view.nbytes - got)
            n = len(data) if data else 0
            view[got:got + n] = data
        if not n:
            raise ChannelClosed("stream ended" + (" in the middle of a message" if got else ""))
        got += n


def read_exact(stream: Stream, n: int, deadline: float | None) -> bytearray:
    buf = bytearray(n)
    if n:
        if isinstance(stream, int):
            _read_into_fd(stream, memoryview(buf), deadline)
        else:
            _read_into_stream(stream, memoryview(buf))
    return buf


class FdReader:
    """Buffered message reader for one file descriptor (the fast path of both sides).

    Reads in chunks of up to 64 KiB, so a small message costs one ``read`` (plus one
    ``poll`` when a deadline is given) instead of three. Large payloads are read straight
    into their final buffer. Keep one reader per fd: it may hold bytes of the next message.
    """

    _CHUNK = 65536

    def __init__(self, fd: int, max_size: int = DEFAULT_MAX_SIZE):
        self.fd = fd
        self.max_size = max_size
        self.buf = bytearray()
        self._poller = select.poll()
        self._poller.register(fd, select.POLLIN | select.POLLHUP | select.POLLERR)

    def _fill(self, need: int, deadline: float | None) -> None:
        """Read until the buffer holds at least ``need`` bytes."""
        buf = self.buf
        while len(buf) < need:
            if deadline is not None:
                _wait(self.fd, select.POLLIN, deadline, self._poller)
            try:
                data = os.read(self.fd, max(self._CHUNK, need - len(buf)))
            except BlockingIOError:
                _wait(self.fd, select.POLLIN, deadline, self._poller)
                continue
            if not data:
                raise ChannelClosed("channel closed by the other side"
                                    + (" in the middle of a message" if buf else ""))
            buf += data

    def recv(self, deadline: float | None = None,
             max_size: int | None = None) -> tuple[dict, dict[str, np.ndarray]]:
        max_size = self.max_size if max_size is None else max_size
        self._fill(PREFIX_SIZE, deadline)
        hlen, plen = parse_prefix(self.buf[:PREFIX_SIZE], max_size)
        hend = PREFIX_SIZE + hlen
        total = hend + plen
        if total - len(self.buf) > JOIN_LIMIT:
            # large payload (images): header first, then read straight into one buffer
            self._fill(hend, deadline)
            header, layout = parse_header(self.buf[PREFIX_SIZE:hend], plen, max_size)
            payload = bytearray(plen)
            have = self.buf[hend:hend + plen]
            payload[:len(have)] = have
            del self.buf[:hend + len(have)]
            if len(have) < plen:
                _read_into_fd(self.fd, memoryview(payload)[len(have):], deadline,
                              self._poller)
            return header, build_arrays(payload, layout)
        self._fill(total, deadline)
        if len(self.buf) == total:
            msg = bytes(self.buf)
            self.buf.clear()
        else:
            with memoryview(self.buf) as mv:
                msg = bytes(mv[:total])
            del self.buf[:total]
        header, layout = parse_header(memoryview(msg)[PREFIX_SIZE:hend], plen, max_size)
        # senders pad the header so that the payload starts 8-aligned (bytes data itself is
        # 16-aligned in CPython); a peer that does not gets a copy instead of a view
        if layout and hend % ALIGN:
            return header, build_arrays(msg[hend:], layout)
        return header, build_arrays(msg, layout, hend)
