"""Unitree's RPC over a :class:`~riskloco.deploy.dds.Participant` (:mod:`riskloco.deploy.sdk`):
the client, the server (the sim bridge's services) and the motion switcher.

Unitree's RPC (``unitree_sdk2py.rpc``): a ``Request_`` on ``rt/api/<service>/request`` carries
an identity (an id unique to the call, the API id), a lease and a policy, and a JSON parameter;
the service answers on ``rt/api/<service>/response`` with the same identity, a status code
(0: done) and JSON data. :class:`RpcClient` and :class:`RpcServer` speak it on this package's
participant (the SDK's own client needs its one-per-process ``ChannelFactory`` and DDS
listeners); the bridge's server is checked against the SDK's ``MotionSwitcherClient`` in the
tests. The motion switcher's ``CheckMode`` answers ``{"form": ..., "name": ...}``; ``name`` is
the built-in controller that owns the motors (``normal``, ``ai``, ``advanced``, ...) and empty
once it is released.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from riskloco.deploy.dds import Participant, require

__all__ = [
    "API_CHECK_MODE",
    "API_RELEASE_MODE",
    "API_SELECT_MODE",
    "API_SPORT_STAND_DOWN",
    "API_VERSION_ID",
    "RPC_ERR_API_NOT_IMPLEMENTED",
    "SERVICE_MOTION_SWITCHER",
    "SERVICE_SPORT",
    "MotionSwitcher",
    "RpcClient",
    "RpcServer",
    "RpcTimeout",
]

SERVICE_MOTION_SWITCHER = "motion_switcher"
SERVICE_SPORT = "sport"
API_VERSION_ID = 1
"""Unitree's internal RPC API id that asks a service for its API version."""
API_CHECK_MODE = 1001
API_SELECT_MODE = 1002
API_RELEASE_MODE = 1003
"""Motion-switcher API ids (``unitree_sdk2py.comm.motion_switcher.motion_switcher_api``)."""
API_SPORT_STAND_DOWN = 1005
"""Sport-service API id of ``StandDown`` (``unitree_sdk2py.go2.sport.sport_api``)."""
RPC_ERR_API_NOT_IMPLEMENTED = 3203
"""Status code of a service that does not implement the API id asked for."""

# ------------------------------------------------------------------------ RPC


class RpcTimeout(RuntimeError):
    """No answer from a service within the time asked."""


def _api_types() -> Any:
    require()
    from unitree_sdk2py.idl.unitree_api.msg import dds_ as api

    return api


def _request_topic(service: str) -> str:
    return f"rt/api/{service}/request"


def _response_topic(service: str) -> str:
    return f"rt/api/{service}/response"


class RpcClient:
    """Calls a Unitree service (``rt/api/<service>/request`` -> ``.../response``) from a
    :class:`Participant`. A request is sent again every ``resend_s`` until its answer comes
    (DDS drops a sample written before the other side's reader is discovered), so only
    idempotent calls belong here (CheckMode, ReleaseMode, StandDown are)."""

    def __init__(self, participant: Participant, service: str):
        api = _api_types()
        self._api = api
        self.service = service
        self._writer = participant.writer(_request_topic(service), api.Request_)
        self._cond = threading.Condition()
        self._answers: dict[int, tuple[int, str, int] | None] = {}
        self._last_id = 0
        self._reader = participant.reader(_response_topic(service), api.Response_, self._on_answers)

    def _on_answers(self, samples: list, arrival: float) -> None:
        with self._cond:
            for r in samples:
                rid = int(r.header.identity.id)
                if rid in self._answers:
                    api_id = int(r.header.identity.api_id)
                    self._answers[rid] = (int(r.header.status.code), str(r.data), api_id)
            self._cond.notify_all()

    def _new_id(self) -> int:
        rid = max(time.monotonic_ns(), self._last_id + 1)
        self._last_id = rid
        return rid

    def call(
        self, api_id: int, parameter: str = "{}", timeout: float = 3.0, resend_s: float = 0.25
    ) -> tuple[int, str]:
        """``(status code, data)`` of one call; raises :class:`RpcTimeout` when no answer
        came within ``timeout`` s. An answer naming another API id reads as code 3105 (the
        SDK's ``RPC_ERR_CLIENT_API_NOT_MATCH``)."""
        api = self._api
        end = time.perf_counter() + timeout
        ids: list[int] = []
        try:
            while True:
                rid = self._new_id()
                with self._cond:
                    self._answers[rid] = None
                ids.append(rid)
                req = api.Request_(
                    header=api.RequestHeader_(
                        identity=api.RequestIdentity_(id=rid, api_id=int(api_id)),
                        lease=api.RequestLease_(id=0),
                        policy=api.RequestPolicy_(priority=0, noreply=False),
                    ),
                    parameter=parameter,
                    binary=[],
                )
                self._writer.write(req)
                resend = min(end, time.perf_counter() + resend_s)
                with self._cond:
                    while True:
                        got = next((self._answers[i] for i in ids if self._answers[i]), None)
                        if got is not None:
                            code, data, answered = got
                            return (code if answered == api_id else 3105), data
                        left = resend - time.perf_counter()
                        if left <= 0:
                            break
                        self._cond.wait(left)
                if time.perf_counter() >= end:
                    raise RpcTimeout(
                        f"no answer from the {self.service!r} service "
                        f"({_request_topic(self.service)}) to API {api_id} within {timeout:g} s"
                    )
        finally:
            with self._cond:
                for i in ids:
                    self._answers.pop(i, None)


class RpcServer:
    """Answers a Unitree service's requests (the sim bridge's motion switcher and sport
    service) in the request reader's thread: ``handlers[api_id](parameter) -> (code, data)``,
    or None for no answer at all (a service that is not running); API id 1 answers
    ``version``; an unknown API id answers 3203, a handler that raises 3202 (the SDK server's
    codes). Requests with ``noreply`` get no answer."""

    def __init__(
        self,
        participant: Participant,
        service: str,
        handlers: dict[int, Callable[[str], tuple[int, str] | None]],
        version: str = "1.0.0.1",
    ):
        api = _api_types()
        self._api = api
        self.service = service
        self.handlers = dict(handlers)
        self.version = version
        self.requests = 0
        self._writer = participant.writer(_response_topic(service), api.Response_)
        self._reader = participant.reader(_request_topic(service), api.Request_, self._on_requests)

    def _on_requests(self, samples: list, arrival: float) -> None:
        api = self._api
        for req in samples:
            self.requests += 1
            ident = req.header.identity
            api_id = int(ident.api_id)
            data = ""
            if api_id == API_VERSION_ID:
                code, data = 0, self.version
            elif api_id not in self.handlers:
                code = RPC_ERR_API_NOT_IMPLEMENTED
            else:
                try:
                    answer = self.handlers[api_id](str(req.parameter))
                except Exception:  # noqa: BLE001  (the SDK's server answers 3202)
                    answer = (3202, "")
                if answer is None:
                    continue
                code, data = answer
            if req.header.policy.noreply:
                continue
            self._writer.write(
                api.Response_(
                    header=api.ResponseHeader_(
                        identity=api.RequestIdentity_(id=int(ident.id), api_id=api_id),
                        status=api.ResponseStatus_(code=int(code)),
                    ),
                    data=data if code == 0 else "",
                    binary=[],
                )
            )


class MotionSwitcher:
    """The Go2's motion switcher (who owns the motors) and the sport service's StandDown,
    over :class:`RpcClient` (the calls of the SDK's ``MotionSwitcherClient`` and
    ``SportClient``)."""

    def __init__(self, participant: Participant):
        self._ms = RpcClient(participant, SERVICE_MOTION_SWITCHER)
        self._sport = RpcClient(participant, SERVICE_SPORT)

    def check_mode(self, timeout: float = 3.0) -> tuple[str, str]:
        """``(form, name)``: ``name`` is the built-in controller that owns the motors, ``""``
        once released. Raises :class:`RpcTimeout`, or RuntimeError for an error code or an
        answer that is not the expected JSON."""
        import json

        code, data = self._ms.call(API_CHECK_MODE, "{}", timeout)
        if code != 0:
            raise RuntimeError(f"motion switcher CheckMode answered error code {code}")
        try:
            d = json.loads(data)
            return str(d.get("form", "")), str(d.get("name", ""))
        except (ValueError, AttributeError) as e:
            raise RuntimeError(f"motion switcher CheckMode answered {data!r}: {e}") from e

    def release_mode(self, timeout: float = 3.0) -> int:
        """ReleaseMode's status code (0: done)."""
        return self._ms.call(API_RELEASE_MODE, "{}", timeout)[0]

    def stand_down(self, timeout: float = 1.0) -> int:
        """The sport service's StandDown status code (0: done). Raises :class:`RpcTimeout`
        when the sport service does not answer (as once it is released)."""
        return self._sport.call(API_SPORT_STAND_DOWN, "{}", timeout)[0]
