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

The parts: :mod:`protocol_codec` (limits, dtypes, errors, ``encode`` and the decoder's checks),
:mod:`protocol_io` (fd / stream I/O, :class:`FdReader`), :mod:`protocol_shm` (the shared segment);
this module holds the public API and re-exports their names. All four must stay importable
without the ``clo`` package (only stdlib + numpy, relative imports among themselves): the child
loads ``clo/runtime`` by path as the stand-alone package ``_clo_runtime`` (see ``child.py``).
"""
from __future__ import annotations

from typing import Any, Mapping, Union

import numpy as np

from .protocol_codec import (DEFAULT_MAX_HEADER, DEFAULT_MAX_SIZE, DTYPES, MAGIC,  # noqa: F401
                             PREFIX_SIZE, ChannelClosed, ChannelTimeout, ProtocolError,
                             build_arrays, encode, parse_header, parse_prefix)
from .protocol_io import FdReader, Stream, read_exact, write_all_fd
from .protocol_shm import SHM_MIN_BYTES, ShmReader, ShmWriter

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
        write_all_fd(stream, buffers, deadline)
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
    hlen, plen = parse_prefix(read_exact(stream, PREFIX_SIZE, deadline), max_size)
    header, layout = parse_header(read_exact(stream, hlen, deadline), plen, max_size)
    payload = bytes(read_exact(stream, plen, deadline))
    return header, build_arrays(payload, layout)
