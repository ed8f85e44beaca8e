"""The wire format: msgpack maps with a schema version and a kind. The only msgpack importer.

Every payload is a map ``{"v": VERSION, "k": kind, ...}``. Decoding checks the version, the kind
expected on the key it arrived on, and every field's type; any problem raises
:class:`CodecError` with a machine-readable ``reason`` (``malformed``, ``oversized``,
``version``, ``kind``, ``field``) that the receiving process counts instead of crashing.
Float arrays travel as little-endian float64 bytes, so values cross the wire bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import msgpack
import numpy as np

from swarm.core.scenario import ScenarioError, convert
from swarm.core.estimators import Fix
from swarm.core.evaluate import FixRecord
from swarm.core.messages import Burst, Inbox, PublishedFix, Reply, RobotSpec, Source

VERSION = 3
#: Largest payload any process accepts, bytes: far above any real message, far below harm.
MAX_PAYLOAD = 4 * 1024 * 1024
#: Most axes of an array in a payload (readings and poses are 2-D).
MAX_ARRAY_DIMS = 2
REJECTION_REASONS = ("malformed", "oversized", "version", "kind", "field")


class CodecError(ValueError):
    """A payload that cannot be decoded; ``reason`` is one of :data:`REJECTION_REASONS`."""

    def __init__(self, reason: str, detail: str) -> None:
        assert reason in REJECTION_REASONS
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


def _pack(kind: str, body: dict) -> bytes:
    return msgpack.packb({"v": VERSION, "k": kind, **body}, use_bin_type=True)


def unpack(payload: bytes, expected: str | tuple[str, ...]) -> dict:
    """Check and unpack a payload of kind ``expected``; returns its map."""
    if len(payload) > MAX_PAYLOAD:
        raise CodecError("oversized", f"{len(payload)} bytes > {MAX_PAYLOAD}")
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=True, max_bin_len=MAX_PAYLOAD)
    except Exception as exc:  # msgpack raises several unrelated types for bad bytes
        raise CodecError("malformed", f"not msgpack: {type(exc).__name__}") from None
    if not isinstance(data, dict):
        raise CodecError("malformed", "payload is not a map")
    if type(data.get("v")) is not int or data["v"] != VERSION:  # True == 1 == 1.0: not a version
        raise CodecError("version", f"schema version {data.get('v')!r}, expected {VERSION}")
    kinds = (expected,) if isinstance(expected, str) else expected
    if data.get("k") not in kinds:
        raise CodecError("kind", f"kind {data.get('k')!r} where {' or '.join(kinds)} was expected")
    return data


def _field(data: dict, name: str, types: type | tuple, optional: bool = False) -> Any:
    value = data.get(name)
    if value is None and optional:
        return None
    if isinstance(value, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
        raise CodecError("field", f"{name}: boolean where {types} was expected")
    if not isinstance(value, types):
        raise CodecError("field", f"{name}: {type(value).__name__} where {types} was expected")
    return value


def _floats(value: Any, name: str, length: int | None = None) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or (length is not None and len(value) != length):
        raise CodecError("field", f"{name}: expected {length or 'some'} numbers")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise CodecError("field", f"{name}: expected numbers")
    return tuple(float(v) for v in value)


def _array(data: dict, name: str, shape_name: str) -> np.ndarray:
    raw = _field(data, name, bytes)
    shape = data.get(shape_name)
    if not (isinstance(shape, list) and all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape)):
        raise CodecError("field", f"{shape_name}: expected a list of sizes")
    # No payload holds more than MAX_PAYLOAD / 8 numbers along any axis; a zero-sized shape
    # with a huge axis (0 x 2**64) would pass the byte count and make numpy raise.
    if len(shape) > MAX_ARRAY_DIMS or any(n > MAX_PAYLOAD // 8 for n in shape):
        raise CodecError("field", f"{shape_name}: {shape} is no array a payload can hold")
    if len(raw) != 8 * math.prod(shape):
        raise CodecError("field", f"{name}: {len(raw)} bytes do not fill shape {shape}")
    return np.frombuffer(raw, dtype="<f8").reshape(shape)


def _name_list(data: dict, name: str) -> tuple[str, ...]:
    value = _field(data, name, list)
    if not all(isinstance(v, str) for v in value):
        raise CodecError("field", f"{name}: expected strings")
    return tuple(value)


# --- Inbox ---------------------------------------------------------------------------------


def _inbox_body(inbox: Inbox) -> dict:
    readings = np.ascontiguousarray(inbox.readings, dtype="<f8")
    return {
        "tick": inbox.tick,
        "ch": inbox.channel,
        # A run is [sender, role, count], and a data message's [sender, role, count, payload].
        "src": [list(s) if s.payload is not None else [s.sender, s.role, s.count] for s in inbox.sources],
        "rd": readings.tobytes(),
        "shape": list(readings.shape),
        "coords": {r: list(c) for r, c in inbox.coordinates.items()},
        "ranges": {r: list(c) for r, c in inbox.ranges.items()},
        "odo": list(inbox.odometry),
        "lost": list(inbox.lost),
    }


def encode_inbox(inbox: Inbox) -> bytes:
    return _pack("inbox", _inbox_body(inbox))


def encode_inboxes(inboxes: list[Inbox], answer: bool = True, resync: bool = False) -> bytes:
    """Several consecutive inboxes of one robot in one message (the ticks it committed to).

    ``answer``: the medium waits for the robot's reply of the last tick; without it every
    tick of the batch is still under the robot's commitment (a long one, delivered in parts).
    ``resync``: the robot was dropped and let in again; it carries on from this tick."""
    return _pack("inboxes", {"items": [_inbox_body(i) for i in inboxes], "answer": answer, "resync": resync})


def _inbox_from(d: dict) -> Inbox:
    readings = _array(d, "rd", "shape")
    sources = []
    for entry in _field(d, "src", list):
        if not (isinstance(entry, list) and len(entry) in (3, 4) and isinstance(entry[0], str) and isinstance(entry[1], str)
                and isinstance(entry[2], int) and not isinstance(entry[2], bool) and entry[2] >= 0
                and (len(entry) == 3 or isinstance(entry[3], bytes))):
            raise CodecError("field", "src: expected [sender, role, count] runs or [sender, role, count, payload] messages")
        sources.append(Source(*entry))
    if readings.ndim != 2 or sum(s.count for s in sources) != readings.shape[0]:
        raise CodecError("field", "rd: rows do not match the sources' packet counts")
    coords, ranges = _field(d, "coords", dict), _field(d, "ranges", dict)
    return Inbox(
        tick=_field(d, "tick", int),
        channel=_field(d, "ch", int),
        sources=tuple(sources),
        readings=readings,
        coordinates={str(r): _floats(c, f"coords.{r}", 3) for r, c in coords.items()},
        ranges={str(r): _floats(c, f"ranges.{r}", 3) for r, c in ranges.items()},
        odometry=_floats(d.get("odo"), "odo", 2),
        lost=_name_list(d, "lost"),
    )


def decode_inbox(payload: bytes) -> Inbox:
    return _inbox_from(unpack(payload, "inbox"))


def decode_inboxes(payload: bytes) -> tuple[list[Inbox], bool, bool]:
    """The inboxes of an ``inbox`` or ``inboxes`` payload, in tick order, whether the medium
    waits for an answer to the last one, and whether the robot is to resynchronize there."""
    d = unpack(payload, ("inbox", "inboxes"))
    if d["k"] == "inbox":
        return [_inbox_from(d)], True, False
    items = _field(d, "items", list)
    if not items or not all(isinstance(item, dict) for item in items):
        raise CodecError("field", "items: expected inbox maps")
    inboxes = [_inbox_from(item) for item in items]
    if any(b.tick != a.tick + 1 for a, b in zip(inboxes, inboxes[1:])):
        raise CodecError("field", "items: ticks are not consecutive")
    return inboxes, _field(d, "answer", bool), _field(d, "resync", bool)


# --- Reply and Burst ----------------------------------------------------------------------


def encode_reply(reply: Reply) -> bytes:
    return _pack(
        "reply",
        {
            "robot": reply.robot,
            "tick": reply.tick,
            "ch": reply.channel,
            "bursts": len(reply.bursts),
            "cmd": list(reply.command),
            "fixes": reply.fixes,
            "done": reply.done,
            "until": reply.until,
        },
    )


def decode_reply(payload: bytes) -> tuple[Reply, int]:
    """A Reply (without its bursts, which travel on tx keys) and how many bursts it sent."""
    d = unpack(payload, "reply")
    reply = Reply(
        robot=_field(d, "robot", str),
        tick=_field(d, "tick", int),
        channel=_field(d, "ch", int),
        command=_floats(d.get("cmd"), "cmd", 2),
        fixes=_field(d, "fixes", int),
        done=_field(d, "done", bool),
        until=_field(d, "until", int),
    )
    bursts = _field(d, "bursts", int)
    if bursts < 0:
        raise CodecError("field", "bursts: negative")
    return reply, bursts


def encode_burst(robot: str, tick: int, seq: int, burst: Burst) -> bytes:
    """Burst number ``seq`` of ``robot``'s reply for ``tick``."""
    return _pack(
        "tx",
        {
            "robot": robot,
            "tick": tick,
            "seq": seq,
            "ch": burst.channel,
            "slots": list(burst.slots),
            "kind": burst.kind,
            "role": burst.role,
            "coords": None if burst.coordinates is None else list(burst.coordinates),
            "ranges": None if burst.ranges is None else list(burst.ranges),
            "data": burst.payload,
        },
    )


def decode_burst(payload: bytes) -> tuple[str, int, int, Burst]:
    """``(robot, tick, seq, burst)`` of a tx payload."""
    d = unpack(payload, "tx")
    slots = _field(d, "slots", list)
    if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in slots):
        raise CodecError("field", "slots: expected non-negative integers")
    if len(set(slots)) != len(slots):  # a transmitter sends one packet per slot
        raise CodecError("field", "slots: a slot repeats")
    coords, ranges = d.get("coords"), d.get("ranges")
    burst = Burst(
        channel=_field(d, "ch", int),
        slots=tuple(slots),
        kind=_field(d, "kind", str),
        role=_field(d, "role", str),
        coordinates=None if coords is None else _floats(coords, "coords", 3),
        ranges=None if ranges is None else _floats(ranges, "ranges", 3),
        payload=_field(d, "data", bytes, optional=True),
    )
    seq = _field(d, "seq", int)
    if seq < 0:
        raise CodecError("field", "seq: negative")
    return _field(d, "robot", str), _field(d, "tick", int), seq, burst


# --- Pose ----------------------------------------------------------------------------------


def encode_pose(pose: PublishedFix) -> bytes:
    fix = pose.fix
    return _pack(
        "pose",
        {
            "robot": pose.robot,
            "tick": pose.tick,
            "index": pose.index,
            "method": fix.method,
            "pos": None if fix.position is None else [float(v) for v in fix.position],
            "hdg": fix.heading,
            "cov": None if fix.covariance is None else [float(v) for v in np.ravel(fix.covariance)],
            "reason": fix.reason,
            "detail": fix.detail,
        },
    )


def decode_pose(payload: bytes) -> PublishedFix:
    d = unpack(payload, "pose")
    position = d.get("pos")
    cov = d.get("cov")
    reason = _field(d, "reason", str, optional=True)
    fix = Fix(
        method=_field(d, "method", str),
        position=None if position is None else np.array(_floats(position, "pos", 3)),
        heading=_field(d, "hdg", (int, float), optional=True),
        covariance=None if cov is None else np.array(_floats(cov, "cov", 16)).reshape(4, 4),
        reason=reason,
        detail=_field(d, "detail", str),
    )
    if fix.ok and (fix.position is None or fix.heading is None):
        raise CodecError("field", "a fix without a reason needs pos and hdg")
    if fix.ok and not (np.all(np.isfinite(fix.position)) and math.isfinite(fix.heading)):
        raise CodecError("field", "pos/hdg not finite")
    return PublishedFix(_field(d, "robot", str), _field(d, "tick", int), _field(d, "index", int), fix)


# --- Truth ---------------------------------------------------------------------------------


def encode_truth(tick: int, ids: list[str], roles: list[str], poses: np.ndarray) -> bytes:
    """Every robot's role and true global pose ``(x, y, z, heading)`` at ``tick``."""
    poses = np.ascontiguousarray(poses, dtype="<f8")
    body = {"tick": tick, "ids": list(ids), "roles": list(roles), "poses": poses.tobytes(), "shape": list(poses.shape)}
    return _pack("truth", body)


def decode_truth(payload: bytes) -> tuple[int, tuple[str, ...], tuple[str, ...], np.ndarray]:
    """``(tick, ids, roles, poses)`` of a truth payload."""
    d = unpack(payload, "truth")
    ids, roles, poses = _name_list(d, "ids"), _name_list(d, "roles"), _array(d, "poses", "shape")
    if poses.shape != (len(ids), 4) or len(roles) != len(ids):
        raise CodecError("field", "poses/roles: shape does not match ids")
    return _field(d, "tick", int), ids, roles, poses


# --- Scored fix ----------------------------------------------------------------------------


def _optional_float(value: float | None) -> float | None:
    return None if value is None else float(value)


def encode_fix_record(record: FixRecord) -> bytes:
    """A fix the medium scored against the truth of its tick (every float a float64, exact)."""
    cov = record.covariance
    return _pack(
        "fix",
        {
            "robot": record.robot,
            "tick": record.tick,
            "index": record.index,
            "t": float(record.sim_time_s),
            "method": record.method,
            "truth": [float(v) for v in record.truth],
            "truth_hdg": float(record.truth_heading_rad),
            "est": None if record.estimate is None else [float(v) for v in record.estimate],
            "hdg": _optional_float(record.heading_rad),
            "err": _optional_float(record.error_m),
            "hdg_err": _optional_float(record.heading_error_rad),
            "reason": record.reason,
            "cov": None if cov is None else [float(v) for row in cov for v in row],
            "cov_n": 0 if cov is None else len(cov),
        },
    )


def _optional_number(d: dict, name: str) -> float | None:
    value = _field(d, name, (int, float), optional=True)
    return None if value is None else float(value)


def decode_fix_record(payload: bytes) -> FixRecord:
    d = unpack(payload, "fix")
    estimate, cov, n = d.get("est"), d.get("cov"), _field(d, "cov_n", int)
    if cov is not None and n < 1:
        raise CodecError("field", "cov_n: a covariance needs at least one row")
    covariance = None if cov is None else _floats(cov, "cov", n * n)
    record = FixRecord(
        robot=_field(d, "robot", str),
        tick=_field(d, "tick", int),
        index=_field(d, "index", int),
        sim_time_s=float(_field(d, "t", (int, float))),
        method=_field(d, "method", str),
        truth=_floats(d.get("truth"), "truth", 3),
        truth_heading_rad=float(_field(d, "truth_hdg", (int, float))),
        estimate=None if estimate is None else _floats(estimate, "est", 3),
        heading_rad=_optional_number(d, "hdg"),
        error_m=_optional_number(d, "err"),
        heading_error_rad=_optional_number(d, "hdg_err"),
        reason=_field(d, "reason", str, optional=True),
        covariance=None if covariance is None else tuple(covariance[i * n:(i + 1) * n] for i in range(n)),
    )
    if (record.estimate is None) != (record.error_m is None) or (record.estimate is None) == (record.reason is None):
        raise CodecError("field", "a scored fix has an estimate and its error, or a reason, never both")
    return record


def encode_ack(service: str, scored: dict[str, int]) -> bytes:
    """``service`` holds the final status and ``scored[robot]`` scored fixes of each robot."""
    return _pack("ack", {"service": service, "scored": dict(scored)})


def _counts(d: dict, name: str) -> dict[str, int]:
    counts = _field(d, name, dict)
    if not all(isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool) and v >= 0
               for k, v in counts.items()):
        raise CodecError("field", f"{name}: expected robot -> count")
    return counts


def decode_ack(payload: bytes) -> tuple[str, dict[str, int]]:
    """``(service, scored)`` of an acknowledgement."""
    d = unpack(payload, "ack")
    return _field(d, "service", str), _counts(d, "scored")


# --- Spec, status, events, control --------------------------------------------------------


def encode_spec(spec: RobotSpec) -> bytes:
    return _pack("spec", {"spec": dataclasses.asdict(spec)})


def decode_spec(payload: bytes) -> RobotSpec:
    d = unpack(payload, "spec")
    try:
        return convert(RobotSpec, _field(d, "spec", dict), "spec", "wire")
    except ScenarioError as exc:
        raise CodecError("field", str(exc)) from None


def encode_status(state: str, tick: int, fixes: dict[str, int], detail: str = "",
                  scored: dict[str, int] | None = None, links: dict[tuple[str, str], int] | None = None) -> bytes:
    """The medium's progress: ``fixes`` per robot as its replies counted them, ``scored`` the
    scored fixes it published per robot, ``links`` the data messages delivered so far per
    ``(sender, receiver)`` (final once ``state`` is an end state)."""
    body = {"state": state, "tick": tick, "fixes": fixes, "detail": detail}
    if scored is not None:
        body["scored"] = dict(scored)
    if links:
        body["links"] = [[sender, receiver, count] for (sender, receiver), count in sorted(links.items())]
    return _pack("status", body)


def _links(d: dict) -> dict[tuple[str, str], int]:
    links = {}
    for entry in _field(d, "links", list):
        if not (isinstance(entry, list) and len(entry) == 3 and isinstance(entry[0], str) and isinstance(entry[1], str)
                and isinstance(entry[2], int) and not isinstance(entry[2], bool) and entry[2] >= 0):
            raise CodecError("field", "links: expected [sender, receiver, count] entries")
        links[entry[0], entry[1]] = entry[2]
    return links


def decode_status(payload: bytes) -> dict:
    """``{"state", "tick", "fixes", "detail", "scored", "links"}`` (``scored`` and ``links``
    empty when not sent)."""
    d = unpack(payload, "status")
    fixes = _field(d, "fixes", dict)
    if not all(isinstance(k, str) and isinstance(v, int) for k, v in fixes.items()):
        raise CodecError("field", "fixes: expected robot -> count")
    scored = _counts(d, "scored") if "scored" in d else {}
    return {"state": _field(d, "state", str), "tick": _field(d, "tick", int), "fixes": fixes,
            "detail": _field(d, "detail", str), "scored": scored, "links": _links(d) if "links" in d else {}}


def encode_event(tick: int, kind: str, robot: str, text: str, **extra: Any) -> bytes:
    return _pack("event", {"tick": tick, "kind": kind, "robot": robot, "text": text, "extra": extra})


def _number_map(value: Any, name: str, types: tuple) -> dict[str, Any]:
    if not isinstance(value, dict) or not all(
        isinstance(k, str) and isinstance(v, types) and not isinstance(v, bool) and math.isfinite(v) and v >= 0
        for k, v in value.items()
    ):
        raise CodecError("field", f"extra.{name}: expected a map of names to non-negative numbers")
    return value


#: The extras an event may carry and how each is checked: rejection counts per kind (ints)
#: and the medium's timing figures (numbers).
EVENT_EXTRAS = {"rejections": (int,), "timing": (int, float)}


def decode_event(payload: bytes) -> dict:
    """``{"tick", "kind", "robot", "text"}`` and the extras of :data:`EVENT_EXTRAS` it carries."""
    d = unpack(payload, "event")
    event = {
        "tick": _field(d, "tick", int),
        "kind": _field(d, "kind", str),
        "robot": _field(d, "robot", str),
        "text": _field(d, "text", str),
    }
    extra = _field(d, "extra", dict)
    unknown = set(extra) - set(EVENT_EXTRAS)
    if unknown:  # nor may an extra stand in for a field checked above
        raise CodecError("field", f"extra: unknown names {sorted(map(str, unknown))}")
    for name, value in extra.items():
        event[name] = _number_map(value, name, EVENT_EXTRAS[name])
    return event


def encode_control(command: str) -> bytes:
    return _pack("control", {"cmd": command})


def decode_control(payload: bytes) -> str:
    return _field(unpack(payload, "control"), "cmd", str)


def encode_names(kind: str, names: list[str]) -> bytes:
    """A list of strings, e.g. an introspection reply of kind ``"introspect"``."""
    return _pack(kind, {"names": list(names)})


def decode_names(payload: bytes, kind: str) -> tuple[str, ...]:
    return _name_list(unpack(payload, kind), "names")
