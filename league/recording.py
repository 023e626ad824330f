"""Evaluation episodes as MCAP files (``<run_dir>/recordings/*.mcap``), readable by ``mcap`` and Foxglove.

Every message is JSON (``message_encoding="json"``) with a JSON schema (``encoding="jsonschema"``). One
message per topic per decision record, stamped with the simulation time of the decision (``log_time`` =
``publish_time`` = sim time in ns, so an episode starts at t = 0):

=================  =============================================================================
topic              message
=================  =============================================================================
``/decision``      ``index``, ``t``, ``shooter_target``, ``keeper_mode``, ``keeper_target``, ``y_hat``
``/ball``          ``index``, ``t``, ``pos`` [x, y, z], ``vel`` [vx, vy, vz]
``/g1/pelvis``     ``index``, ``t``, ``pos``
``/g1/kick_foot``  ``index``, ``t``, ``pos``
``/go2/base``      ``index``, ``t``, ``pos``
``/scene``         a ``foxglove.SceneUpdate`` (ball, bodies, and with a pitch the goal and the targets)
                   for Foxglove's 3D panel
``/episode``       the summary, once, at the last decision's time: ``outcome``, ``side``, ``seed``,
                   ``initiator_member``, ``responder_member`` and any further JSON-able entries
``/sim/qpos``      only when every record carries ``qpos`` (``env.record_qpos``): ``index``, ``t``,
                   ``qpos``, the MuJoCo world's generalized positions, enough to re-render the decision
                   (:mod:`actors.keyframes`)
=================  =============================================================================

Non-finite floats (NaN, ±inf) become ``null``, since JSON has no spelling for them. Files are built in
memory and written atomically (temp file, fsync, rename), so a reader never sees a partial recording.

Calling loop (the league's evaluation step)::

    result = worker.evaluate(EvalRequest(init, resp, episodes, seed, record=cfg.league.record_eval))
    for e, records in enumerate(result.recordings):
        stats = result.episodes[e]
        write_episode_mcap(run_dir / RECORDINGS_DIR / f"it{iteration:04d}-{init_id}v{resp_id}-{e}.mcap",
                           records, {"outcome": stats.outcome, "side": stats.side,
                                     "seed": episode_seed(seed, e), "initiator_member": init_id,
                                     "responder_member": resp_id}, pitch=cfg.env.pitch)

    records, summary = read_episode_mcap(path)      # plain dicts, e.g. for analysis or tests
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import Writer

from actors.env import DecisionRecord
from configs.schema import PitchConfig
from league.checkpoint import atomic_write_bytes

RECORDINGS_DIR = "recordings"
FORMAT = "penalty-league/recording/1"
PROFILE = ""                          # no ROS profile: plain JSON messages

TOPIC_DECISION = "/decision"
TOPIC_BALL = "/ball"
TOPIC_PELVIS = "/g1/pelvis"
TOPIC_KICK_FOOT = "/g1/kick_foot"
TOPIC_GO2_BASE = "/go2/base"
TOPIC_SCENE = "/scene"
TOPIC_EPISODE = "/episode"
TOPIC_QPOS = "/sim/qpos"

RECORD_FIELDS = ("t", "shooter_target", "keeper_mode", "keeper_target", "ball_pos", "ball_vel", "g1_pelvis",
                 "kick_foot", "go2_base", "y_hat")
SUMMARY_REQUIRED = ("outcome", "side")


class RecordingError(ValueError):
    """A recording cannot be written (bad input) or read (not an MCAP file, or missing/inconsistent topics)."""


# ------------------------------------------------------------------------------------------------ schemas
_NUM = {"type": ["number", "null"]}
_VEC3 = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
_STAMPED = {"index": {"type": "integer", "minimum": 0, "description": "decision index in the episode"},
            "t": {"type": "number", "description": "simulation time of the decision (s)"}}


def _object_schema(title: str, description: str, properties: dict[str, Any], required: Sequence[str],
                   additional: bool = False) -> dict[str, Any]:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "description": description,
            "type": "object", "properties": properties, "required": list(required),
            "additionalProperties": additional}


SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    TOPIC_DECISION: ("penalty_league.Decision", _object_schema(
        "penalty_league.Decision", "strategic commands issued at one decision (10 Hz)",
        {**_STAMPED,
         "shooter_target": {"type": "number", "description": "initiator aim: lateral target on the goal plane (m)"},
         "keeper_mode": {"type": "string", "enum": ["defer", "cover", "decoy"]},
         "keeper_target": {"type": "number", "description": "lateral point the keeper covers (m)"},
         "y_hat": {"type": ["array", "null"], "items": _NUM,
                   "description": "frozen estimator's side probabilities in the responder observation"}},
        ["index", "t", "shooter_target", "keeper_mode", "keeper_target", "y_hat"])),
    TOPIC_BALL: ("penalty_league.Ball", _object_schema(
        "penalty_league.Ball", "ball centre in the world frame when the decision was issued",
        {**_STAMPED, "pos": {**_VEC3, "description": "position (m)"},
         "vel": {**_VEC3, "description": "linear velocity (m/s)"}}, ["index", "t", "pos", "vel"])),
    **{topic: (name, _object_schema(name, desc, {**_STAMPED, "pos": {**_VEC3, "description": "position (m)"}},
                                    ["index", "t", "pos"]))
       for topic, name, desc in (
           (TOPIC_PELVIS, "penalty_league.G1Pelvis", "G1 pelvis (floating base) position"),
           (TOPIC_KICK_FOOT, "penalty_league.G1KickFoot", "G1 kicking (right) foot geom centre"),
           (TOPIC_GO2_BASE, "penalty_league.Go2Base", "Go2 base (floating base) position"))},
    TOPIC_EPISODE: ("penalty_league.Episode", _object_schema(
        "penalty_league.Episode", "summary of the recorded episode",
        {"outcome": {"type": "string", "description": "goal, save, miss, fall or timeout"},
         "side": {"type": "integer", "description": "realized side Y: region 0..K-1, -1 centre, -2 outside"},
         "seed": {"type": ["integer", "null"]},
         "initiator_member": {"type": ["integer", "null"], "description": "pool member id of the initiator"},
         "responder_member": {"type": ["integer", "null"], "description": "pool member id of the responder"},
         "decisions": {"type": "integer", "description": "number of decision records in this file"}},
        SUMMARY_REQUIRED, additional=True)),
}

_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_XYZ = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_POSE = {"type": "object", "properties": {
    "position": _XYZ, "orientation": {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}
_SHAPE = {"type": "object", "properties": {"pose": _POSE, "size": _XYZ, "color": _COLOR}}
SCENE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema", "title": "foxglove.SceneUpdate",
    "description": "subset of Foxglove's SceneUpdate used here (spheres, cubes, texts)", "type": "object",
    "properties": {
        "deletions": {"type": "array"},
        "entities": {"type": "array", "items": {"type": "object", "properties": {
            "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"}, "lifetime": _TIME,
            "frame_locked": {"type": "boolean"}, "metadata": {"type": "array"},
            "spheres": {"type": "array", "items": _SHAPE}, "cubes": {"type": "array", "items": _SHAPE},
            "texts": {"type": "array", "items": {"type": "object", "properties": {
                "pose": _POSE, "billboard": {"type": "boolean"}, "font_size": {"type": "number"},
                "scale_invariant": {"type": "boolean"}, "color": _COLOR, "text": {"type": "string"}}}},
            **{k: {"type": "array"} for k in ("arrows", "cylinders", "lines", "triangles", "models")}}}}},
    "required": ["deletions", "entities"],
}
SCHEMAS[TOPIC_SCENE] = ("foxglove.SceneUpdate", SCENE_SCHEMA)
SCHEMAS[TOPIC_QPOS] = ("penalty_league.Qpos", _object_schema(
    "penalty_league.Qpos", "the MuJoCo world's generalized positions (qpos) at the decision",
    {**_STAMPED, "qpos": {"type": "array", "items": _NUM}}, ["index", "t", "qpos"]))
TOPICS = (TOPIC_DECISION, TOPIC_BALL, TOPIC_PELVIS, TOPIC_KICK_FOOT, TOPIC_GO2_BASE, TOPIC_SCENE, TOPIC_EPISODE)
_PER_DECISION = (TOPIC_DECISION, TOPIC_BALL, TOPIC_PELVIS, TOPIC_KICK_FOOT, TOPIC_GO2_BASE)


# ------------------------------------------------------------------------------------------------ helpers
def _plain(value: Any) -> Any:
    """JSON-native copy of ``value``: numpy → Python, tuples → lists, non-finite floats → None."""
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool) or value is None or isinstance(value, (int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    raise RecordingError(f"cannot store a {type(value).__name__} in a JSON recording: {value!r}")


def _field(record: DecisionRecord | Mapping[str, Any], name: str) -> Any:
    if isinstance(record, Mapping):
        if name not in record:
            raise RecordingError(f"decision record lacks {name!r}")
        return record[name]
    return getattr(record, name)


def _qpos(record: DecisionRecord | Mapping[str, Any]) -> Any:
    return record.get("qpos") if isinstance(record, Mapping) else getattr(record, "qpos", None)


def _ns(t: float) -> int:
    if not math.isfinite(t) or t < 0:
        raise RecordingError(f"decision time must be finite and >= 0, got {t}")
    return int(round(t * 1e9))


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _xyz(p: Sequence[float]) -> dict[str, float]:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def _shape(pos: Sequence[float], size: Sequence[float], rgba: tuple[float, float, float, float]) -> dict[str, Any]:
    return {"pose": {"position": _xyz(pos), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "size": _xyz(size), "color": dict(zip("rgba", rgba, strict=True))}


def _entity(ns: int, eid: str, spheres: list | None = None, cubes: list | None = None,
            texts: list | None = None) -> dict[str, Any]:
    return {"timestamp": _stamp(ns), "frame_id": "world", "id": eid, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False, "metadata": [], "arrows": [], "cubes": cubes or [], "spheres": spheres or [],
            "cylinders": [], "lines": [], "triangles": [], "texts": texts or [], "models": []}


def _finite3(p: Any) -> bool:
    return p is not None and len(p) == 3 and all(v is not None for v in p)


def _scene(ns: int, rec: dict[str, Any], pitch: PitchConfig | None) -> dict[str, Any]:
    """A foxglove.SceneUpdate for one decision (entities keep their ids, so each update replaces the last)."""
    radius = pitch.ball_radius if pitch is not None else 0.11
    bodies: list[dict[str, Any]] = []
    if _finite3(rec["ball_pos"]):
        bodies.append(_entity(ns, "ball", spheres=[_shape(rec["ball_pos"], [2 * radius] * 3, (1.0, 1.0, 1.0, 1.0))]))
    if _finite3(rec["g1_pelvis"]):
        bodies.append(_entity(ns, "g1_pelvis", spheres=[_shape(rec["g1_pelvis"], [0.25] * 3, (0.2, 0.4, 1.0, 0.9))]))
    if _finite3(rec["kick_foot"]):
        bodies.append(_entity(ns, "g1_kick_foot",
                              spheres=[_shape(rec["kick_foot"], [0.1] * 3, (0.4, 0.8, 1.0, 0.9))]))
    if _finite3(rec["go2_base"]):
        bodies.append(_entity(ns, "go2_base", cubes=[_shape(rec["go2_base"], (0.45, 0.3, 0.2), (1.0, 0.55, 0.1, 0.9))]))
    if pitch is not None:
        gx, half, h, pr = pitch.goal_distance, pitch.goal_width / 2, pitch.goal_height, pitch.post_radius
        white = (0.9, 0.9, 0.9, 1.0)
        goal = [_shape((gx, -half - pr, h / 2), (2 * pr, 2 * pr, h), white),
                _shape((gx, half + pr, h / 2), (2 * pr, 2 * pr, h), white),
                _shape((gx, 0.0, h + pr), (2 * pr, 2 * half + 4 * pr, 2 * pr), white)]
        goal += [_shape((gx, c, h / 2), (0.01, 2 * pitch.region_half_width, h), (0.2, 0.9, 0.3, 0.2))
                 for c in pitch.region_centers]
        bodies.append(_entity(ns, "goal", cubes=goal))
        marks = [_shape((gx, rec["shooter_target"], 0.3), [0.12] * 3, (1.0, 0.1, 0.1, 0.9))]
        if rec["keeper_mode"] == "cover":
            marks.append(_shape((gx - 0.05, rec["keeper_target"], 0.3), [0.12] * 3, (1.0, 0.55, 0.1, 0.9)))
        bodies.append(_entity(ns, "targets", spheres=marks))
    label = (f"t={rec['t']:.2f}s  shooter→{rec['shooter_target']:+.2f}  keeper {rec['keeper_mode']}"
             + (f"→{rec['keeper_target']:+.2f}" if rec["keeper_mode"] == "cover" else ""))
    text = {"pose": {"position": {"x": 3.0, "y": 0.0, "z": 2.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "billboard": True, "font_size": 14.0, "scale_invariant": True, "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
            "text": label}
    bodies.append(_entity(ns, "label", texts=[text]))
    return {"deletions": [], "entities": bodies}


def _encode(msg: Mapping[str, Any]) -> bytes:
    return json.dumps(msg, allow_nan=False, separators=(",", ":")).encode("utf-8")


# ------------------------------------------------------------------------------------------------ API
def write_episode_mcap(path: str | Path, records: Sequence[DecisionRecord | Mapping[str, Any]],
                       summary: Mapping[str, Any], *, pitch: PitchConfig | None = None) -> Path:
    """Write one episode's decision log and summary to ``path`` (atomically) and return the path.

    Args:
        path: destination ``.mcap`` file; parent folders are created.
        records: the episode's decision log (``EpisodeState.log`` / ``EvalResult.recordings[i]``), or dicts
            with the same fields (what :func:`read_episode_mcap` returns), in decision order.
        summary: JSON-able mapping with at least ``outcome`` and ``side``; conventionally also ``seed``,
            ``initiator_member`` and ``responder_member`` (pool member ids). ``decisions`` is filled in.
        pitch: when given, ``/scene`` also draws the goal, the aim regions and the commanded targets.

    Raises:
        RecordingError: no records, a missing summary key, a decreasing or non-finite decision time, or a
            value that is not JSON-able.
    """
    if not records:
        raise RecordingError("an episode recording needs at least one decision record")
    missing = [k for k in SUMMARY_REQUIRED if k not in summary]
    if missing:
        raise RecordingError(f"episode summary lacks {missing} (has {sorted(summary)})")
    rows = [{name: _plain(_field(r, name)) for name in RECORD_FIELDS} for r in records]
    qpos = [_qpos(r) for r in records]
    with_qpos = all(q is not None for q in qpos)
    times = [_ns(float(r["t"])) for r in rows]
    if any(b < a for a, b in zip(times, times[1:], strict=False)):
        raise RecordingError("decision times must not decrease")
    summary_msg = {**_plain(dict(summary)), "decisions": len(rows)}

    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start(profile=PROFILE, library="penalty-league")
    channels: dict[str, int] = {}
    for topic in (*TOPICS, TOPIC_QPOS) if with_qpos else TOPICS:
        name, schema = SCHEMAS[topic]
        sid = writer.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode("utf-8"))
        channels[topic] = writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
    writer.add_metadata("penalty-league", {"format": FORMAT, "decisions": str(len(rows))})

    def put(topic: str, ns: int, msg: Mapping[str, Any], seq: int) -> None:
        writer.add_message(channels[topic], log_time=ns, publish_time=ns, data=_encode(msg), sequence=seq)

    for i, (rec, ns) in enumerate(zip(rows, times, strict=True)):
        head = {"index": i, "t": rec["t"]}
        put(TOPIC_DECISION, ns, {**head, "shooter_target": rec["shooter_target"], "keeper_mode": rec["keeper_mode"],
                                 "keeper_target": rec["keeper_target"], "y_hat": rec["y_hat"]}, i)
        put(TOPIC_BALL, ns, {**head, "pos": rec["ball_pos"], "vel": rec["ball_vel"]}, i)
        put(TOPIC_PELVIS, ns, {**head, "pos": rec["g1_pelvis"]}, i)
        put(TOPIC_KICK_FOOT, ns, {**head, "pos": rec["kick_foot"]}, i)
        put(TOPIC_GO2_BASE, ns, {**head, "pos": rec["go2_base"]}, i)
        put(TOPIC_SCENE, ns, _scene(ns, rec, pitch), i)
        if with_qpos:
            put(TOPIC_QPOS, ns, {**head, "qpos": _plain(qpos[i])}, i)
    put(TOPIC_EPISODE, times[-1], summary_msg, 0)
    writer.finish()
    return atomic_write_bytes(path, buf.getvalue())


def read_episode_mcap(path: str | Path) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Read a file written by :func:`write_episode_mcap`.

    Returns:
        ``(records, summary)``: one plain dict per decision with the :class:`~actors.env.DecisionRecord`
        fields (vectors as lists of floats, ``y_hat`` a list or None, ``qpos`` a list or None when the file
        has no ``/sim/qpos``, non-finite values as None), in decision order; and the ``/episode`` summary dict (with ``decisions``).

    Raises:
        RecordingError: the file is missing, not a readable MCAP, or lacks a topic for some decision.
    """
    p = Path(path)
    if not p.is_file():
        raise RecordingError(f"{p}: recording not found")
    per_topic: dict[str, dict[int, dict[str, Any]]] = {t: {} for t in (*_PER_DECISION, TOPIC_QPOS)}
    summary: dict[str, Any] | None = None
    try:
        with open(p, "rb") as f:
            reader = make_reader(f)
            for _schema, channel, message in reader.iter_messages(topics=[*_PER_DECISION, TOPIC_QPOS, TOPIC_EPISODE]):
                if channel.message_encoding != "json":
                    raise RecordingError(f"{p}: {channel.topic} is {channel.message_encoding!r}, expected json")
                msg = json.loads(message.data)
                if channel.topic == TOPIC_EPISODE:
                    summary = msg
                else:
                    per_topic[channel.topic][int(msg["index"])] = msg
    except (McapError, OSError, EOFError, ValueError, KeyError, TypeError) as err:
        if isinstance(err, RecordingError):
            raise
        raise RecordingError(f"{p}: not a readable episode recording ({type(err).__name__}: {err})") from None
    if summary is None:
        raise RecordingError(f"{p}: no {TOPIC_EPISODE} message")
    indices = sorted(per_topic[TOPIC_DECISION])
    if indices != list(range(len(indices))):
        raise RecordingError(f"{p}: {TOPIC_DECISION} indices are not 0..n-1")
    if per_topic[TOPIC_QPOS] and sorted(per_topic[TOPIC_QPOS]) != indices:
        raise RecordingError(f"{p}: {TOPIC_QPOS} does not cover every decision")
    records: list[dict[str, Any]] = []
    for i in indices:
        absent = [t for t in _PER_DECISION if i not in per_topic[t]]
        if absent:
            raise RecordingError(f"{p}: decision {i} has no message on {absent}")
        dec, ball = per_topic[TOPIC_DECISION][i], per_topic[TOPIC_BALL][i]
        try:
            records.append({
                "t": dec["t"], "shooter_target": dec["shooter_target"], "keeper_mode": dec["keeper_mode"],
                "keeper_target": dec["keeper_target"], "ball_pos": ball["pos"], "ball_vel": ball["vel"],
                "g1_pelvis": per_topic[TOPIC_PELVIS][i]["pos"], "kick_foot": per_topic[TOPIC_KICK_FOOT][i]["pos"],
                "go2_base": per_topic[TOPIC_GO2_BASE][i]["pos"], "y_hat": dec["y_hat"],
                "qpos": per_topic[TOPIC_QPOS][i]["qpos"] if per_topic[TOPIC_QPOS] else None})
        except KeyError as err:
            raise RecordingError(f"{p}: decision {i} lacks field {err}") from None
    return records, summary


__all__ = ["RECORDINGS_DIR", "RECORD_FIELDS", "SCHEMAS", "TOPICS", "RecordingError", "read_episode_mcap",
           "write_episode_mcap"]
