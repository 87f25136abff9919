"""A remote MLflow tracking server (`tracking_uri=http://host:port`, docs/ARCHITECTURE.md,
Tracking stores): one probe before a sweep, an export or a report touches it, so a server that
is down, is not MLflow or refuses us is one line naming the URI, not MLflow's minutes of
retries ending in a urllib3 traceback.
"""
from __future__ import annotations

import base64
import json
import os
import socket
import urllib.error
import urllib.request

from selfd.tracking.tracker import TrackingError

TIMEOUT_S = 10.0
_SEARCH = "/api/2.0/mlflow/experiments/search?max_results=1"
_answered: set[str] = set()  # servers this process has found answering (one probe each)


def _headers() -> dict[str, str]:
    """The credentials MLflow's own client would send (MLFLOW_TRACKING_TOKEN or user/password)."""
    if token := os.environ.get("MLFLOW_TRACKING_TOKEN"):
        return {"Authorization": f"Bearer {token}"}
    user, password = os.environ.get("MLFLOW_TRACKING_USERNAME"), os.environ.get("MLFLOW_TRACKING_PASSWORD")
    if user and password:
        return {"Authorization": "Basic " + base64.b64encode(f"{user}:{password}".encode()).decode()}
    return {}


def _get(uri: str, path: str) -> bytes:
    request = urllib.request.Request(uri.rstrip("/") + path, headers=_headers())
    with urllib.request.urlopen(request, timeout=TIMEOUT_S) as response:
        return response.read()


def _reason(exc: Exception, path: str) -> str:
    """Why a probe of `path` failed, in words (the URI is named by the caller)."""
    if isinstance(exc, urllib.error.HTTPError):
        if exc.code in (401, 403):
            return (f"the server refused the request: HTTP {exc.code} {exc.reason} (set MLFLOW_TRACKING_TOKEN "
                    "or MLFLOW_TRACKING_USERNAME and MLFLOW_TRACKING_PASSWORD)")
        if exc.code == 404:
            return f"not an MLflow tracking server (HTTP 404 for {path})"
        return f"the tracking server failed: HTTP {exc.code} {exc.reason} for {path}"
    cause = getattr(exc, "reason", exc)
    if isinstance(cause, ConnectionRefusedError):
        return "no tracking server answers (connection refused); start one: README, Tracking server"
    if isinstance(cause, (socket.timeout, TimeoutError)):
        return f"the tracking server did not answer within {TIMEOUT_S:g} s"
    if isinstance(cause, socket.gaierror):
        return "cannot resolve the host"
    return f"cannot reach the tracking server: {cause}"


def check_server(uri: str) -> None:
    """TrackingError unless `uri` is an MLflow tracking server that answers a search."""
    if uri in _answered:
        return
    for path in ("/health", _SEARCH):
        try:
            body = _get(uri, path)
        except (urllib.error.URLError, OSError) as exc:
            raise TrackingError(f"{uri}: {_reason(exc, path.split('?')[0])}") from exc
    try:
        json.loads(body)
    except ValueError:
        raise TrackingError(f"{uri}: not an MLflow tracking server ({_SEARCH.split('?')[0]} "
                            "returned no JSON)") from None
    _answered.add(uri)
