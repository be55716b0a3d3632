"""The read-only, lazy observation object handed to policy code.

Self-contained (stdlib + numpy): the sandboxed child loads this file by path, without
importing the ``clo`` package.
"""
from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, Callable, Iterable, Iterator

import numpy as np

__all__ = [
    "Observation",
    "ObservationFieldRemoved",
    "UnknownObservationField",
    "ObservationFetchError",
    "ObservationExpired",
    "freeze",
]


class ObservationFieldRemoved(KeyError):
    """The field exists in the full observation but the observation config removed it."""

    def __init__(self, field: str, message: str | None = None):
        self.field = field
        self.message = message or f"field {field!r} is not available under this observation config"
        super().__init__(self.message)

    def __str__(self) -> str:  # KeyError would show repr(message)
        return self.message


class UnknownObservationField(KeyError):
    """The field name does not exist at all."""

    def __init__(self, field: Any, available: Iterable[str]):
        self.field = field
        self.available = sorted(available)
        self.message = (f"unknown observation field {field!r}; available fields: "
                        + ", ".join(self.available))
        super().__init__(self.message)

    def __str__(self) -> str:
        return self.message


class ObservationFetchError(RuntimeError):
    """The parent could not produce a lazy field (simulator/renderer side error)."""


class ObservationExpired(RuntimeError):
    """A lazy field was read from an observation after its step ended."""


def freeze(value: Any) -> Any:
    """Read-only view of a JSON-like value: dict -> mappingproxy, list -> tuple, arrays -> RO."""
    if isinstance(value, np.ndarray):
        if value.flags.writeable:
            value = value.view()
            value.flags.writeable = False
        return value
    if isinstance(value, dict):
        return MappingProxyType({k: freeze(v) for k, v in value.items()})
    if isinstance(value, list):
        return tuple(freeze(v) for v in value)
    return value


_MISSING = object()


class Observation(Mapping):
    """``obs[name]`` for eager and lazy fields; removed fields raise ObservationFieldRemoved.

    * ``keys()`` / ``iter`` / ``len`` / ``in`` cover the *present* fields (eager + lazy).
    * A lazy field is fetched from the parent on first read and cached for the rest of the
      step (at most one fetch per field per step).
    * ``obs.get(name, default)`` returns ``default`` for removed and unknown fields (both are
      ``KeyError``\\ s), like any Mapping.
    * Reading ``items()`` / ``values()`` reads (and so fetches) every lazy field.
    * After the step ends the object stays usable for eager fields and already fetched lazy
      fields; reading a not-yet-fetched lazy field then raises ObservationExpired.
    """

    __slots__ = ("_eager", "_lazy", "_absent", "_cache", "_fetch", "_live", "__weakref__")

    FieldRemoved = ObservationFieldRemoved
    UnknownField = UnknownObservationField

    def __init__(self, eager: dict[str, Any], lazy: Iterable[str] = (),
                 absent: dict[str, str] | None = None,
                 fetch: Callable[[str], Any] | None = None):
        self._eager = eager
        self._lazy = tuple(n for n in lazy if n not in eager)
        self._absent = dict(absent or {})
        self._cache: dict[str, Any] = {}
        self._fetch = fetch
        self._live = True

    def __getitem__(self, key: str) -> Any:
        value = self._eager.get(key, _MISSING) if isinstance(key, str) else _MISSING
        if value is not _MISSING:
            return value
        value = self._cache.get(key, _MISSING) if isinstance(key, str) else _MISSING
        if value is not _MISSING:
            return value
        if isinstance(key, str) and key in self._lazy:
            if not self._live or self._fetch is None:
                raise ObservationExpired(
                    f"lazy field {key!r} was not read during its step; an observation object "
                    "only serves lazy fields while its step (reset/act call) is running")
            value = freeze(self._fetch(key))
            self._cache[key] = value
            return value
        if isinstance(key, str) and key in self._absent:
            raise ObservationFieldRemoved(key, self._absent[key])
        raise UnknownObservationField(key, self.keys())

    def __iter__(self) -> Iterator[str]:
        yield from self._eager
        yield from self._lazy

    def __len__(self) -> int:
        return len(self._eager) + len(self._lazy)

    def __contains__(self, key: object) -> bool:
        return key in self._eager or key in self._lazy

    def keys(self):  # a real list is friendlier to print than a KeysView
        return list(self)

    @property
    def removed(self) -> dict[str, str]:
        """Names of the fields removed by the observation config, with the reason."""
        return dict(self._absent)

    @property
    def lazy_fields(self) -> tuple[str, ...]:
        return self._lazy

    def is_fetched(self, key: str) -> bool:
        return key in self._eager or key in self._cache

    def _expire(self) -> None:
        self._live = False
        self._fetch = None

    def __setitem__(self, key, value):
        raise TypeError("the observation is read-only")

    def __delitem__(self, key):
        raise TypeError("the observation is read-only")

    def __repr__(self) -> str:
        parts = list(self._eager) + [f"{n}(lazy)" for n in self._lazy]
        return f"Observation({', '.join(parts)})"
