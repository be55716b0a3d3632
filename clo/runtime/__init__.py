"""Sandboxed policy runtime: run untrusted policy packages in a separate, limited process.

Public API::

    from clo.runtime import PolicyProcess, PolicyError, SandboxConfig
    from clo.runtime import Observation, ObservationFieldRemoved
    from clo.runtime import protocol   # send / recv (JSON header + raw numpy arrays, no pickle)

Importing this package is cheap (stdlib + numpy) and never imports the simulator.
"""
from .observation import (Observation, ObservationExpired, ObservationFetchError,
                          ObservationFieldRemoved, UnknownObservationField)
from .policy_process import ERROR_KINDS, PolicyError, PolicyProcess
from .sandbox import SandboxConfig, available_backends, resolve_backend
from . import protocol

__all__ = [
    "PolicyProcess", "PolicyError", "ERROR_KINDS", "SandboxConfig", "available_backends",
    "resolve_backend", "Observation", "ObservationFieldRemoved", "UnknownObservationField",
    "ObservationFetchError", "ObservationExpired", "protocol",
]
