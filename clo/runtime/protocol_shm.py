"""The shared-memory segment of :mod:`protocol` for large arrays (parent -> child only).

The parent (:class:`ShmWriter`) writes arrays into a sealed ``memfd``; the message header carries
only their ``[name, dtype, shape, offset]`` entries (key ``"shm"`` of the user header). The child
(:class:`ShmReader`) maps the segment read-only and copies each array out. Only stdlib + numpy
(the sandboxed child loads this module as ``_clo_runtime.protocol_shm``, without the ``clo``
package).
"""
from __future__ import annotations

import fcntl
import math
import mmap
import os
from typing import Any, Mapping

import numpy as np

from .protocol_codec import DTYPES, MAX_ARRAYS, MAX_NAME, MAX_NDIM, ProtocolError, wire_array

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
            wire, arr = wire_array(name, arr)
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
        if type(specs) is not list or len(specs) > MAX_ARRAYS:
            raise ProtocolError("shared-memory table must be a list")
        out: dict[str, np.ndarray] = {}
        for spec in specs:
            if (type(spec) is not list or len(spec) != 4 or type(spec[0]) is not str
                    or type(spec[2]) is not list or type(spec[3]) is not int):
                raise ProtocolError(f"bad shared-memory spec {str(spec)[:100]}")
            name, wire, shape, off = spec
            dt = DTYPES.get(wire) if type(wire) is str else None
            if dt is None or not name or len(name) > MAX_NAME or name in out:
                raise ProtocolError(f"bad shared-memory spec {str(spec)[:100]}")
            if len(shape) > MAX_NDIM or any(type(d) is not int or d < 0 for d in shape):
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
