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

Large arrays may instead travel through a shared-memory segment (:class:`ShmWriter` in the
parent, :class:`ShmReader` in the child): the parent writes them into a sealed ``memfd`` and the
message header carries only ``[name, dtype, shape, offset]`` entries (key ``"shm"`` of the user
header); the child maps the segment read-only and copies each array out (so arrays the policy
keeps stay valid after the segment is reused). Data flows one way only (parent -> child): the
parent never reads the segment, so nothing the child could do to it reaches the parent.

This module must stay importable on its own (only stdlib + numpy): the child loads it by file
path, without importing the ``clo`` package.
"""
from __future__ import annotations

import fcntl
import json
import math
import mmap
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
    "ShmWriter",
    "ShmReader",
    "SHM_MIN_BYTES",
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


# ----------------------------------------------------------------------------------------------
# shared memory for large arrays (parent -> child only)

#: Arrays smaller than this go inline in the message (a copy through the pipe is cheaper than
#: the extra bookkeeping).
SHM_MIN_BYTES = 16 * 1024
_SHM_ALIGN = 64
_F_SEAL_FUTURE_WRITE = 0x10  # Linux >= 5.1: no new writable mappings / write() by anyone


class ShmWriter:
    """Parent side: an anonymous ``memfd`` segment of fixed size, mapped read-write here.

    ``reader_fd()`` opens a read-only descriptor for the child (passed with ``pass_fds``; under
    bwrap the sandbox's private ``/dev/shm`` is not involved). The segment is sealed against
    resizing (so the child can never see SIGBUS) and, where the kernel has it, against new
    writable mappings (so not even a re-open through ``/proc`` gives the child write access).

    ``put(arrays)`` lays the arrays out from offset 0 and returns their ``[name, dtype, shape,
    offset]`` specs, or ``None`` when they do not fit (the caller then sends them inline).
    Every message starts again at offset 0: the child copies the arrays out as soon as it
    receives the message, before it sends anything back, so the next message may overwrite
    the segment.
    """

    def __init__(self, size: int, name: str = "clo-obs"):
        self.size = int(size)
        if self.size <= 0:
            raise ValueError("shared memory size must be positive")
        self.fd = os.memfd_create(name, os.MFD_CLOEXEC | getattr(os, "MFD_ALLOW_SEALING", 2))
        try:
            os.fchmod(self.fd, 0o400)  # no re-open for writing through /proc by another uid
            os.ftruncate(self.fd, self.size)
            self.map = mmap.mmap(self.fd, self.size)
            seals = fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_GROW
            try:
                fcntl.fcntl(self.fd, fcntl.F_ADD_SEALS, seals | _F_SEAL_FUTURE_WRITE)
            except OSError:  # older kernel: size seals only
                fcntl.fcntl(self.fd, fcntl.F_ADD_SEALS, seals)
            fcntl.fcntl(self.fd, fcntl.F_ADD_SEALS, fcntl.F_SEAL_SEAL)
        except BaseException:
            os.close(self.fd)
            raise
        self.bytes_written = 0

    def reader_fd(self) -> int:
        """A new read-only descriptor of the segment (the caller closes it after the spawn)."""
        return os.open(f"/proc/self/fd/{self.fd}", os.O_RDONLY | os.O_CLOEXEC)

    def put(self, arrays: Mapping[str, np.ndarray]) -> list | None:
        specs = []
        plan = []
        off = 0
        for name, arr in arrays.items():
            wire, arr = _wire_array(name, arr)
            off += -off % _SHM_ALIGN
            if off + arr.nbytes > self.size:
                return None
            plan.append((arr, off))
            specs.append([name, wire, list(arr.shape), off])
            off += arr.nbytes
        for arr, o in plan:
            if arr.nbytes:
                dst = np.ndarray(arr.shape, dtype=arr.dtype, buffer=self.map, offset=o)
                np.copyto(dst, arr, casting="no")
                del dst
        self.bytes_written += off
        return specs

    def close(self) -> None:
        m, self.map = getattr(self, "map", None), None
        if m is not None:
            try:
                m.close()
            except BufferError:  # a view is still alive somewhere: let the GC unmap it
                pass
        fd, self.fd = getattr(self, "fd", None), None
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass


class ShmReader:
    """Child side: the segment mapped read-only; ``read(specs)`` returns private RO copies.

    (CPython's ``mmap`` keeps a duplicate of the descriptor: read-only, the segment sealed, so
    it allows nothing beyond reading.)
    """

    def __init__(self, mapping: mmap.mmap):
        self.map = mapping
        self.size = len(mapping)

    def read(self, specs: Any) -> dict[str, np.ndarray]:
        if type(specs) is not list or len(specs) > _MAX_ARRAYS:
            raise ProtocolError("shared-memory table must be a list")
        out: dict[str, np.ndarray] = {}
        for spec in specs:
            if (type(spec) is not list or len(spec) != 4 or type(spec[0]) is not str
                    or type(spec[2]) is not list or type(spec[3]) is not int):
                raise ProtocolError(f"bad shared-memory spec {str(spec)[:100]}")
            name, wire, shape, off = spec
            dt = DTYPES.get(wire) if type(wire) is str else None
            if dt is None or not name or len(name) > _MAX_NAME or name in out:
                raise ProtocolError(f"bad shared-memory spec {str(spec)[:100]}")
            if len(shape) > _MAX_NDIM or any(type(d) is not int or d < 0 for d in shape):
                raise ProtocolError(f"array {name!r}: bad shape {str(shape)[:100]}")
            nbytes = math.prod(shape) * dt.itemsize
            if off < 0 or off + nbytes > self.size:
                raise ProtocolError(f"array {name!r}: {nbytes} bytes at offset {off} do not fit "
                                    f"the shared segment of {self.size} bytes")
            if nbytes:
                arr = np.ndarray(tuple(shape), dtype=dt, buffer=self.map, offset=off).copy()
            else:
                arr = np.empty(tuple(shape), dtype=dt)
            arr.flags.writeable = False
            out[name] = arr
        return out
