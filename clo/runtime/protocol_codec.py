"""The message codec of :mod:`protocol`: limits, dtypes, errors, ``encode`` and the decoder's checks.

Wire format (see :mod:`protocol`): a 16-byte prefix, a JSON header padded to 8 bytes, then the
arrays' raw little-endian bytes, each 8-aligned. The decoder never allocates beyond the limits
before a message has been checked, and builds only JSON values and whitelisted plain dtypes.

Only stdlib + numpy: the sandboxed child loads this module (as ``_clo_runtime.protocol_codec``)
without the ``clo`` package.
"""
from __future__ import annotations

import json
import struct
from typing import Any, Mapping

import numpy as np

MAGIC = b"CLO1"
_PREFIX = struct.Struct("<4sIQ")
PREFIX_SIZE = _PREFIX.size
ALIGN = 8
#: Default cap for one whole message (prefix + header + payload).
DEFAULT_MAX_SIZE = 256 * 1024 * 1024
#: Cap for the JSON header alone (the part that is parsed by ``json``).
DEFAULT_MAX_HEADER = 4 * 1024 * 1024
MAX_NDIM = 32
MAX_ARRAYS = 1024
MAX_NAME = 256
#: Below this total size a message is joined into one buffer and written with one syscall.
JOIN_LIMIT = 256 * 1024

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

_ZEROS = b"\0" * ALIGN
_dumps = json.JSONEncoder(separators=(",", ":"), ensure_ascii=False).encode
_loads = json.JSONDecoder().decode


class ProtocolError(Exception):
    """Malformed, oversized or unexpected message."""


class ChannelClosed(ProtocolError):
    """The other side closed the channel (EOF), possibly in the middle of a message."""


class ChannelTimeout(ProtocolError):
    """A deadline passed while reading or writing a message."""


# ----------------------------------------------------------------------------------------------
# encoding


def wire_array(name: str, arr: Any) -> tuple[str, np.ndarray]:
    """``(wire dtype name, C-contiguous little-endian array)``; TypeError for anything else."""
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
    if arr.ndim > MAX_NDIM:
        raise TypeError(f"array {name!r}: too many dimensions ({arr.ndim})")
    if not arr.flags.c_contiguous:  # (np.ascontiguousarray would turn 0-d into 1-d)
        arr = arr.copy(order="C")
    return wire, arr


def _payload(arrays: Mapping[str, np.ndarray] | None) -> tuple[list, list, int]:
    """The array table, the payload's buffers (8-aligned, zero padding) and its length."""
    specs: list = []
    chunks: list = []
    payload = 0
    if not arrays:
        return specs, chunks, payload
    if len(arrays) > MAX_ARRAYS:
        raise ValueError(f"too many arrays ({len(arrays)} > {MAX_ARRAYS})")
    for name, arr in arrays.items():
        if type(name) is not str or not name or len(name) > MAX_NAME:
            raise ValueError(f"bad array name {name!r}")
        wire, arr = wire_array(name, arr)
        specs.append([name, wire, arr.shape])
        pad = -payload % ALIGN
        if pad:
            chunks.append(_ZEROS[:pad])
            payload += pad
        n = arr.nbytes
        if n:
            # small arrays: one copy is cheaper than a memoryview chain
            chunks.append(arr.tobytes() if n <= 65536
                          else memoryview(arr.reshape(-1).view(np.uint8)))
            payload += n
    return specs, chunks, payload


def _header_bytes(header: Mapping[str, Any], specs: list) -> bytes:
    """The JSON header, padded with blanks to a multiple of 8 bytes."""
    try:
        try:
            hbytes = _dumps({"h": header, "a": specs}).encode("utf-8")
        except UnicodeEncodeError:  # lone surrogates (e.g. from undecodable bytes): escape
            hbytes = json.dumps({"h": header, "a": specs}, separators=(",", ":")).encode()
    except (TypeError, ValueError) as exc:
        raise TypeError(f"header is not JSON-serialisable: {exc}") from None
    pad = -len(hbytes) % ALIGN  # JSON allows trailing blanks: keep the payload 8-aligned
    if pad:
        hbytes += b" " * pad
    return hbytes


def encode(header: Mapping[str, Any], arrays: Mapping[str, np.ndarray] | None = None,
           max_size: int = DEFAULT_MAX_SIZE) -> list:
    """Encode one message into a list of buffers (bytes / memoryviews)."""
    if not isinstance(header, Mapping):
        raise TypeError("header must be a dict")
    specs, chunks, payload = _payload(arrays)
    hbytes = _header_bytes(header, specs)
    total = PREFIX_SIZE + len(hbytes) + payload
    if total > max_size:
        raise ValueError(f"message of {total} bytes exceeds the maximum of {max_size} bytes")
    if len(hbytes) > DEFAULT_MAX_HEADER:
        raise ValueError(f"header of {len(hbytes)} bytes exceeds {DEFAULT_MAX_HEADER} bytes")
    return [_PREFIX.pack(MAGIC, len(hbytes), payload), hbytes, *chunks]


# ----------------------------------------------------------------------------------------------
# decoding


def parse_prefix(prefix, max_size: int) -> tuple[int, int]:
    """``(header length, payload length)`` of a 16-byte prefix, checked against the limits."""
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


def _outer_header(hbytes) -> tuple[dict, list]:
    """The JSON header's ``(user header, array table)``, their types checked."""
    try:
        outer = _loads(str(hbytes, "utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ProtocolError(f"header is not valid JSON: {exc}") from None
    if type(outer) is not dict or len(outer) != 2 or "h" not in outer or "a" not in outer:
        raise ProtocolError("header must be an object with keys 'h' and 'a'")
    header, specs = outer["h"], outer["a"]
    if type(header) is not dict:
        raise ProtocolError("user header must be a JSON object")
    if type(specs) is not list or len(specs) > MAX_ARRAYS:
        raise ProtocolError(f"array table must be a list of at most {MAX_ARRAYS} entries")
    return header, specs


def _array_spec(spec: Any, seen: set, max_size: int) -> tuple[str, np.dtype, list, int]:
    """One ``[name, dtype, shape]`` entry of the array table -> ``(name, dtype, shape, count)``."""
    if (type(spec) is not list or len(spec) != 3 or type(spec[0]) is not str
            or type(spec[2]) is not list):
        raise ProtocolError(f"bad array spec {str(spec)[:100]}")
    name, wire, shape = spec
    if not name or len(name) > MAX_NAME or name in seen:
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
    if len(shape) > MAX_NDIM:
        raise ProtocolError(f"array {name!r}: bad shape (ndim {len(shape)})")
    return name, dt, shape, count


def parse_header(hbytes, plen: int, max_size: int) -> tuple[dict, list]:
    """Validate the JSON header and compute the array layout (nothing is allocated)."""
    header, specs = _outer_header(hbytes)
    layout = []
    offset = 0
    seen: set = set()
    for spec in specs:
        name, dt, shape, count = _array_spec(spec, seen, max_size)
        nbytes = count * dt.itemsize
        offset += -offset % ALIGN
        if nbytes > max_size or offset + nbytes > plen:
            raise ProtocolError(f"array {name!r}: {nbytes} bytes do not fit the payload "
                                f"of {plen} bytes")
        layout.append((name, dt, shape, offset, count))
        offset += nbytes
    if offset != plen:
        raise ProtocolError(f"payload length {plen} does not match the array table "
                            f"({offset} bytes)")
    return header, layout


def build_arrays(payload, layout: list, base: int = 0) -> dict[str, np.ndarray]:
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
