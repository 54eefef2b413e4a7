"""The server's errors as exceptions that keep the gRPC status code, the message and, for
INVALID_ARGUMENT, the request field the server names (its google.rpc.BadRequest)."""

from __future__ import annotations

import importlib.util
import os
from typing import Optional

import grpc


class RatslamError(Exception):
    """A call the server refused or could not answer.

    `code` is the grpc.StatusCode, `message` the server's text (written for a person to act
    on), `field` the request field at fault when the server named one (e.g. "open.mode"),
    else None.
    """

    def __init__(self, code: grpc.StatusCode, message: str, field: Optional[str] = None):
        self.code = code
        self.message = message
        self.field = field
        where = f" (field {field})" if field else ""
        super().__init__(f"{code.name}: {message}{where}")


class InvalidArgument(RatslamError):
    """INVALID_ARGUMENT or OUT_OF_RANGE: the request was wrong; `field` says where."""


class NotFound(RatslamError):
    """NOT_FOUND: no such map (or landmark, or session to resume)."""


class AlreadyExists(RatslamError):
    """ALREADY_EXISTS: a map of that name exists."""


class Unauthenticated(RatslamError):
    """UNAUTHENTICATED or PERMISSION_DENIED: no token, a wrong one, or a read-only one for a write."""


class ResourceExhausted(RatslamError):
    """RESOURCE_EXHAUSTED: a server limit (sessions, maps, message size, disk)."""


class Unavailable(RatslamError):
    """UNAVAILABLE: the server is down, restarting or draining; retry, resuming streams."""


_CLASSES = {
    grpc.StatusCode.INVALID_ARGUMENT: InvalidArgument,
    grpc.StatusCode.OUT_OF_RANGE: InvalidArgument,
    grpc.StatusCode.NOT_FOUND: NotFound,
    grpc.StatusCode.ALREADY_EXISTS: AlreadyExists,
    grpc.StatusCode.UNAUTHENTICATED: Unauthenticated,
    grpc.StatusCode.PERMISSION_DENIED: Unauthenticated,
    grpc.StatusCode.RESOURCE_EXHAUSTED: ResourceExhausted,
    grpc.StatusCode.UNAVAILABLE: Unavailable,
}

_rpc_modules = None


def _rpc():
    """google.rpc's status_pb2 and error_details_pb2: googleapis-common-protos' when it is
    installed (loading a second copy would clash with it), else the copy generated into
    this package."""
    global _rpc_modules
    if _rpc_modules is None:
        try:
            from google.rpc import error_details_pb2, status_pb2

            _rpc_modules = (status_pb2, error_details_pb2)
            return _rpc_modules
        except ImportError:
            pass
        folder = os.path.join(os.path.dirname(__file__), "_googleapis", "google", "rpc")
        loaded = []
        for name in ("status_pb2", "error_details_pb2"):
            spec = importlib.util.spec_from_file_location(f"ratslam._googleapis.{name}",
                                                          os.path.join(folder, f"{name}.py"))
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            loaded.append(module)
        _rpc_modules = tuple(loaded)
    return _rpc_modules


def _field_of(error: grpc.RpcError) -> Optional[str]:
    try:
        return _bad_request_field(error)
    except Exception:  # details that do not parse must not hide the error itself
        return None


def _bad_request_field(error: grpc.RpcError) -> Optional[str]:
    metadata = getattr(error, "trailing_metadata", lambda: None)() or ()
    for key, value in metadata:
        if key != "grpc-status-details-bin":
            continue
        status_pb2, error_details_pb2 = _rpc()
        status = status_pb2.Status.FromString(value)
        for detail in status.details:
            bad = error_details_pb2.BadRequest()
            if detail.Unpack(bad) and bad.field_violations:
                return bad.field_violations[0].field
    return None


def from_grpc(error: grpc.RpcError) -> RatslamError:
    """The exception for a failed call."""
    code = error.code() if hasattr(error, "code") else grpc.StatusCode.UNKNOWN
    message = error.details() if hasattr(error, "details") else str(error)
    cls = _CLASSES.get(code, RatslamError)
    return cls(code, message or "", _field_of(error))
