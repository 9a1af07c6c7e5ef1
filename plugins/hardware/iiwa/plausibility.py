"""What a decoded FRI monitoring message must look like before the client acts on it.

A datagram can decode as a valid protobuf message and still make no sense: an enum value the
protocol does not define, six joint values for a seven-axis arm, NaN positions, a send period of
0 ms or 100 s. :func:`check_monitoring` turns such a message into an :class:`Implausible`
error, which :class:`~cell.plugins.hardware.iiwa.session.FriSession` counts and drops, like a
datagram that does not decode. Nothing here raises anything else.

The limits on the timing fields are assumptions about Sunrise's ``FRIConfiguration``: a send
period of 1–100 ms, a receive multiplier ≥ 1 and a command period (send period × multiplier)
of at most 100 ms.
"""

from __future__ import annotations

import math
from typing import Any

from cell.plugins.hardware.iiwa.codec import DecodeError
from cell.plugins.hardware.iiwa.fri_schema import ClientCommandMode, ConnectionQuality, OverlayType, SafetyState, \
    SessionState

MIN_SEND_PERIOD_MS = 1
MAX_SEND_PERIOD_MS = 100
MAX_COMMAND_PERIOD_MS = 100

_SESSION = frozenset(int(v) for v in SessionState)
_QUALITY = frozenset(int(v) for v in ConnectionQuality)
_SAFETY = frozenset(int(v) for v in SafetyState)
_MODE = frozenset(int(v) for v in ClientCommandMode)
_OVERLAY = frozenset(int(v) for v in OverlayType)
_JOINT_FIELDS = (("monitorData", "measuredJointPosition"), ("monitorData", "commandedJointPosition"),
                 ("monitorData", "measuredTorque"), ("monitorData", "commandedTorque"),
                 ("monitorData", "externalTorque"), ("ipoData", "jointPosition"))


class Implausible(DecodeError):
    """A monitoring message decoded but its content makes no sense. ``field`` names the
    offending field (e.g. ``monitorData.measuredJointPosition``)."""

    def __init__(self, message: str, field: str) -> None:
        super().__init__(message)
        self.field = field


def _values(msg: dict[str, Any], part: str, name: str) -> list[float] | None:
    d = msg.get(part)
    if not d:
        return None
    v = d.get(name)
    return None if v is None else v.get("value")


def check_monitoring(msg: dict[str, Any], n_joints: int, pinned_period_ms: int | None = None,
                     pinned_multiplier: int | None = None) -> tuple[int, int]:
    """Check a decoded ``FRIMonitoringMessage`` for an arm of ``n_joints`` joints and return its
    (send period ms, receive multiplier).

    ``pinned_period_ms`` / ``pinned_multiplier``: the values this session already accepted (a
    controller does not change them within a session). Both fields must be present: the SDK
    reads a missing one as 0.
    Raises :class:`Implausible` naming the first bad field.
    """
    ci = msg.get("connectionInfo")
    if not ci:
        raise Implausible("monitoring message without connectionInfo", "connectionInfo")
    if ci.get("sessionState") not in _SESSION:
        raise Implausible(f"unknown sessionState {ci.get('sessionState')}", "connectionInfo.sessionState")
    if ci.get("quality") not in _QUALITY:
        raise Implausible(f"unknown quality {ci.get('quality')}", "connectionInfo.quality")
    period = ci.get("sendPeriod")
    mult = ci.get("receiveMultiplier")
    if period is None:  # the SDK would read 0 ms
        raise Implausible("monitoring message without sendPeriod", "connectionInfo.sendPeriod")
    if mult is None:
        raise Implausible("monitoring message without receiveMultiplier", "connectionInfo.receiveMultiplier")
    if not MIN_SEND_PERIOD_MS <= period <= MAX_SEND_PERIOD_MS:
        raise Implausible(f"sendPeriod {period} ms outside {MIN_SEND_PERIOD_MS}–{MAX_SEND_PERIOD_MS} ms",
                          "connectionInfo.sendPeriod")
    if mult < 1 or period * mult > MAX_COMMAND_PERIOD_MS:
        raise Implausible(f"receiveMultiplier {mult} with sendPeriod {period} ms", "connectionInfo.receiveMultiplier")
    if pinned_period_ms is not None and period != pinned_period_ms:
        raise Implausible(f"sendPeriod changed within the session ({pinned_period_ms} -> {period} ms)",
                          "connectionInfo.sendPeriod")
    if pinned_multiplier is not None and mult != pinned_multiplier:
        raise Implausible(f"receiveMultiplier changed within the session ({pinned_multiplier} -> {mult})",
                          "connectionInfo.receiveMultiplier")
    ri = msg.get("robotInfo") or {}
    if "safetyState" in ri and ri["safetyState"] not in _SAFETY:
        raise Implausible(f"unknown safetyState {ri['safetyState']}", "robotInfo.safetyState")
    if "numberOfJoints" in ri and ri["numberOfJoints"] != n_joints:
        raise Implausible(f"numberOfJoints {ri['numberOfJoints']}, expected {n_joints}", "robotInfo.numberOfJoints")
    ipo = msg.get("ipoData") or {}
    if "clientCommandMode" in ipo and ipo["clientCommandMode"] not in _MODE:
        raise Implausible(f"unknown clientCommandMode {ipo['clientCommandMode']}", "ipoData.clientCommandMode")
    if "overlayType" in ipo and ipo["overlayType"] not in _OVERLAY:
        raise Implausible(f"unknown overlayType {ipo['overlayType']}", "ipoData.overlayType")
    tp = ipo.get("trackingPerformance")
    if tp is not None and not math.isfinite(tp):
        raise Implausible("non-finite trackingPerformance", "ipoData.trackingPerformance")
    for part, name in _JOINT_FIELDS:
        v = _values(msg, part, name)
        if v is None:
            continue
        if len(v) != n_joints:
            raise Implausible(f"{part}.{name} has {len(v)} values, expected {n_joints}", f"{part}.{name}")
        for x in v:
            if not math.isfinite(x):
                raise Implausible(f"{part}.{name} is not finite", f"{part}.{name}")
    if _values(msg, "monitorData", "measuredJointPosition") is None:
        raise Implausible("monitoring message without measuredJointPosition", "monitorData.measuredJointPosition")
    st = ci["sessionState"]
    if st in (SessionState.COMMANDING_WAIT, SessionState.COMMANDING_ACTIVE) and \
            _values(msg, "ipoData", "jointPosition") is None:
        raise Implausible("commanding state without ipoData.jointPosition", "ipoData.jointPosition")
    return int(period), int(mult)
