"""Length-prefixed message codec between the parent and the sandboxed policy child.

A message is a JSON header plus zero or more named numpy arrays sent as raw bytes::

    prefix   16 bytes  struct "<4sIQ": magic b"CLO1", header length, payload length
    header   JSON (UTF-8) object {"h": <user header dict>, "a": [[name, dtype, shape], ...]},
             padded with blanks to a multiple of 8 bytes
    payload  the arrays' bytes, C order, little endian, each starting at an 8-byte aligned
             offset (zero padding in between); the layout follows from the header alone

Nothing is ever pickled: the parent decodes data from an untrusted child, so the decoder only
builds ``dict``/``list``/``str``/numbers (``json``) and numpy arrays of whitelisted plain dtypes
(``np.frombuffer``, no object dtype). Every length, dtype, shape and name is checked before any
allocation beyond ``max_size``; a malformed message raises :class:`ProtocolError`.

This module must stay importable on its own (only stdlib + numpy): the child loads it by file
path, without importing the ``clo`` package.
"""
from __future__ import annotations

import json
import math
import os
import select
import struct
import time
from typing import Any, BinaryIO, Mapping, Union

import numpy as np

__all__ = [
    "ProtocolError",
    "ChannelClosed",
    "ChannelTimeout",
    "FdReader",
    "send",
    "recv",
    "DTYPES",
    "DEFAULT_MAX_SIZE",
    "MAGIC",
]

MAGIC = b"CLO1"
_PREFIX = struct.Struct("<4sIQ")
PREFIX_SIZE = _PREFIX.size
_ALIGN = 8
#: Default cap for one whole message (prefix + header + payload).
DEFAULT_MAX_SIZE = 256 * 1024 * 1024
#: Cap for the JSON header alone (the part that is parsed by ``json``).
DEFAULT_MAX_HEADER = 4 * 1024 * 1024
_MAX_NDIM = 32
_MAX_ARRAYS = 1024
_MAX_NAME = 256
# Below this total size a message is joined into one buffer and written with one syscall.
_JOIN_LIMIT = 256 * 1024

#: Whitelisted dtypes by wire name. Wire bytes are always little endian.
DTYPES: dict[str, np.dtype] = {
    "bool": np.dtype(np.bool_),
    "uint8": np.dtype("<u1"),
    "int32": np.dtype("<i4"),
    "int64": np.dtype("<i8"),
    "float32": np.dtype("<f4"),
    "float64": np.dtype("<f8"),
}
_WIRE_NAME = {np.dtype(np.bool_): "bool", np.dtype(np.uint8): "uint8",
              np.dtype(np.int32): "int32", np.dtype(np.int64): "int64",
              np.dtype(np.float32): "float32", np.dtype(np.float64): "float64"}

Stream = Union[int, BinaryIO]


class ProtocolError(Exception):
    """Malformed, oversized or unexpected message."""


class ChannelClosed(ProtocolError):
    """The other side closed the channel (EOF), possibly in the middle of a message."""


class ChannelTimeout(ProtocolError):
    """A deadline passed while reading or writing a message."""


# ----------------------------------------------------------------------------------------------
# encoding


def _wire_array(name: str, arr: Any) -> tuple[str, np.ndarray]:
    if not isinstance(arr, np.ndarray):
        raise TypeError(f"array {name!r}: expected numpy.ndarray, got {type(arr).__name__}")
    dt = arr.dtype
    wire = _WIRE_NAME.get(dt)  # native/little-endian plain dtypes: the fast path
    if wire is None:
        wire = _WIRE_NAME.get(dt.newbyteorder("=")) if dt.byteorder in "<>=|" else None
        if wire is None or dt.fields is not None:
            raise TypeError(f"array {name!r}: dtype {dt} is not allowed "
                            f"(allowed: {', '.join(DTYPES)})")
    if dt is not DTYPES[wire] and dt != DTYPES[wire]:  # big endian -> little endian
        arr = arr.astype(DTYPES[wire])
    if arr.ndim > _MAX_NDIM:
        raise TypeError(f"array {name!r}: too many dimensions ({arr.ndim})")
    if not arr.flags.c_contiguous:  # (np.ascontiguousarray would turn 0-d into 1-d)
        arr = arr.copy(order="C")
    return wire, arr


def encode(header: Mapping[str, Any], arrays: Mapping[str, np.ndarray] | None = None,
           max_size: int = DEFAULT_MAX_SIZE) -> list:
    """Encode one message into a list of buffers (bytes / memoryviews)."""
    if not isinstance(header, Mapping):
        raise TypeError("header must be a dict")
    specs = []
    chunks: list = []
    payload = 0
    if arrays:
        if len(arrays) > _MAX_ARRAYS:
            raise ValueError(f"too many arrays ({len(arrays)} > {_MAX_ARRAYS})")
        for name, arr in arrays.items():
            if type(name) is not str or not name or len(name) > _MAX_NAME:
                raise ValueError(f"bad array name {name!r}")
            wire, arr = _wire_array(name, arr)
            specs.append([name, wire, arr.shape])
            pad = -payload % _ALIGN
            if pad:
                chunks.append(_ZEROS[:pad])
                payload += pad
            n = arr.nbytes
            if n:
                # small arrays: one copy is cheaper than a memoryview chain
                chunks.append(arr.tobytes() if n <= 65536
                              else memoryview(arr.reshape(-1).view(np.uint8)))
                payload += n
    try:
        try:
            hbytes = _dumps({"h": header, "a": specs}).encode("utf-8")
        except UnicodeEncodeError:  # lone surrogates (e.g. from undecodable bytes): escape
            hbytes = json.dumps({"h": header, "a": specs}, separators=(",", ":")).encode()
    except (TypeError, ValueError) as exc:
        raise TypeError(f"header is not JSON-serialisable: {exc}") from None
    pad = -len(hbytes) % _ALIGN  # JSON allows trailing blanks: keep the payload 8-aligned
    if pad:
        hbytes += b" " * pad
    total = PREFIX_SIZE + len(hbytes) + payload
    if total > max_size:
        raise ValueError(f"message of {total} bytes exceeds the maximum of {max_size} bytes")
    if len(hbytes) > DEFAULT_MAX_HEADER:
        raise ValueError(f"header of {len(hbytes)} bytes exceeds {DEFAULT_MAX_HEADER} bytes")
    return [_PREFIX.pack(MAGIC, len(hbytes), payload), hbytes, *chunks]


_ZEROS = b"\0" * _ALIGN
_dumps = json.JSONEncoder(separators=(",", ":"), ensure_ascii=False).encode
_loads = json.JSONDecoder().decode


def _parse_prefix(prefix, max_size: int) -> tuple[int, int]:
    magic, hlen, plen = _PREFIX.unpack(prefix)
    if magic != MAGIC:
        raise ProtocolError(f"bad magic {bytes(magic)!r} (expected {MAGIC!r}); "
                            "the peer wrote something that is not a protocol message")
    if hlen > DEFAULT_MAX_HEADER or hlen > max_size:
        raise ProtocolError(f"header length {hlen} exceeds the limit")
    if PREFIX_SIZE + hlen + plen > max_size:
        raise ProtocolError(f"message of {PREFIX_SIZE + hlen + plen} bytes exceeds the "
                            f"maximum of {max_size} bytes")
    return hlen, plen


def _parse_header(hbytes, plen: int, max_size: int) -> tuple[dict, list]:
    """Validate the JSON header and compute the array layout (nothing is allocated)."""
    try:
        outer = _loads(str(hbytes, "utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ProtocolError(f"header is not valid JSON: {exc}") from None
    if type(outer) is not dict or len(outer) != 2 or "h" not in outer or "a" not in outer:
        raise ProtocolError("header must be an object with keys 'h' and 'a'")
    header, specs = outer["h"], outer["a"]
    if type(header) is not dict:
        raise ProtocolError("user header must be a JSON object")
    if type(specs) is not list or len(specs) > _MAX_ARRAYS:
        raise ProtocolError(f"array table must be a list of at most {_MAX_ARRAYS} entries")
    layout = []
    offset = 0
    seen = set()
    for spec in specs:
        if (type(spec) is not list or len(spec) != 3 or type(spec[0]) is not str
                or type(spec[2]) is not list):
            raise ProtocolError(f"bad array spec {str(spec)[:100]}")
        name, wire, shape = spec
        if not name or len(name) > _MAX_NAME or name in seen:
            raise ProtocolError(f"bad or duplicate array name {name[:100]!r}")
        seen.add(name)
        dt = DTYPES.get(wire) if type(wire) is str else None
        if dt is None:
            raise ProtocolError(f"array {name!r}: dtype {str(wire)[:40]!r} is not allowed")
        count = 1
        for d in shape:
            if type(d) is not int or d < 0 or d > max_size:
                raise ProtocolError(f"array {name!r}: bad shape {str(shape)[:100]}")
            count *= d
        if len(shape) > _MAX_NDIM:
            raise ProtocolError(f"array {name!r}: bad shape (ndim {len(shape)})")
        nbytes = count * dt.itemsize
        offset += -offset % _ALIGN
        if nbytes > max_size or offset + nbytes > plen:
            raise ProtocolError(f"array {name!r}: {nbytes} bytes do not fit the payload "
                                f"of {plen} bytes")
        layout.append((name, dt, shape, offset, count))
        offset += nbytes
    if offset != plen:
        raise ProtocolError(f"payload length {plen} does not match the array table "
                            f"({offset} bytes)")
    return header, layout


def _build_arrays(payload, layout: list, base: int = 0) -> dict[str, np.ndarray]:
    """Zero-copy read-only arrays over ``payload[base:]`` (bytes: read-only for good)."""
    arrays: dict[str, np.ndarray] = {}
    ro = isinstance(payload, bytes)
    for name, dt, shape, off, count in layout:
        if count:
            arr = np.frombuffer(payload, dtype=dt, count=count, offset=base + off)
            if len(shape) != 1:
                arr = arr.reshape(shape)
        else:
            arr = np.empty(shape, dtype=dt)
            arr.flags.writeable = False
        if not ro:
            arr.flags.writeable = False
        arrays[name] = arr
    return arrays


# ----------------------------------------------------------------------------------------------
# raw I/O on fds (with optional deadline) or on binary streams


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


def _write_all_fd(fd: int, buffers: list, deadline: float | None) -> None:
    total = 0
    for b in buffers:
        total += len(b) if type(b) is bytes else b.nbytes
    if total <= _JOIN_LIMIT:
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


def _read_exact(stream: Stream, n: int, deadline: float | None) -> bytearray:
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
        hlen, plen = _parse_prefix(self.buf[:PREFIX_SIZE], max_size)
        hend = PREFIX_SIZE + hlen
        total = hend + plen
        if total - len(self.buf) > _JOIN_LIMIT:
            # large payload (images): header first, then read straight into one buffer
            self._fill(hend, deadline)
            header, layout = _parse_header(self.buf[PREFIX_SIZE:hend], plen, max_size)
            payload = bytearray(plen)
            have = self.buf[hend:hend + plen]
            payload[:len(have)] = have
            del self.buf[:hend + len(have)]
            if len(have) < plen:
                _read_into_fd(self.fd, memoryview(payload)[len(have):], deadline,
                              self._poller)
            return header, _build_arrays(payload, layout)
        self._fill(total, deadline)
        if len(self.buf) == total:
            msg = bytes(self.buf)
            self.buf.clear()
        else:
            with memoryview(self.buf) as mv:
                msg = bytes(mv[:total])
            del self.buf[:total]
        header, layout = _parse_header(memoryview(msg)[PREFIX_SIZE:hend], plen, max_size)
        # senders pad the header so that the payload starts 8-aligned (bytes data itself is
        # 16-aligned in CPython); a peer that does not gets a copy instead of a view
        if layout and hend % _ALIGN:
            return header, _build_arrays(msg[hend:], layout)
        return header, _build_arrays(msg, layout, hend)


# ----------------------------------------------------------------------------------------------
# public API


def send(stream: Stream, header: Mapping[str, Any],
         arrays: Mapping[str, np.ndarray] | None = None, *,
         max_size: int = DEFAULT_MAX_SIZE, deadline: float | None = None) -> int:
    """Send one message; returns its size in bytes.

    ``stream`` is a file descriptor (``int``; blocking or non-blocking) or a binary stream with
    ``write`` (flushed afterwards). ``deadline`` (``time.monotonic()`` value, fds only) bounds
    the time spent waiting for a full pipe.
    """
    buffers = encode(header, arrays, max_size=max_size)
    if isinstance(stream, int):
        _write_all_fd(stream, buffers, deadline)
    else:
        for b in buffers:
            stream.write(b)
        if hasattr(stream, "flush"):
            stream.flush()
    return sum(len(b) if isinstance(b, bytes) else b.nbytes for b in buffers)


def recv(stream: Union[Stream, FdReader], *, max_size: int = DEFAULT_MAX_SIZE,
         deadline: float | None = None) -> tuple[dict, dict[str, np.ndarray]]:
    """Receive one message and return ``(header, arrays)``.

    ``stream``: an :class:`FdReader` (fastest), a file descriptor (read exactly, unbuffered)
    or a binary stream. Arrays are zero-copy views of the receive buffer and read-only.
    Raises :class:`ChannelClosed` on EOF, :class:`ChannelTimeout` when ``deadline`` passes
    (fds only), :class:`ProtocolError` on anything malformed.
    """
    if isinstance(stream, FdReader):
        return stream.recv(deadline, max_size)
    hlen, plen = _parse_prefix(_read_exact(stream, PREFIX_SIZE, deadline), max_size)
    header, layout = _parse_header(_read_exact(stream, hlen, deadline), plen, max_size)
    payload = bytes(_read_exact(stream, plen, deadline))
    return header, _build_arrays(payload, layout)
