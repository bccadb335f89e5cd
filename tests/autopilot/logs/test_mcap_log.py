"""MCAP logging: the mcap reader opens the log, every channel has a Foxglove or JSON schema that its
messages validate against (jsonschema), timestamps and metadata are recorded, and the writer flushes
by wall time."""

import json
import math
import time
from importlib.metadata import version

import jsonschema
import numpy as np
import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader

from autopilot.config import load_autopilot_config
from autopilot.logs.mcap_log import LogConfig, McapLogger

# Field names of the Foxglove messages, typed from Foxglove's published schema definitions.
FOXGLOVE_FIELDS = {
    "foxglove.FrameTransform": {
        "timestamp",
        "parent_frame_id",
        "child_frame_id",
        "translation",
        "rotation",
    },
    "foxglove.LocationFix": {
        "timestamp",
        "frame_id",
        "latitude",
        "longitude",
        "altitude",
        "position_covariance",
        "position_covariance_type",
    },
    "foxglove.Log": {"timestamp", "level", "message", "name", "file", "line"},
    "foxglove.SceneUpdate": {"deletions", "entities"},
}
SCENE_ENTITY_FIELDS = {
    "timestamp",
    "frame_id",
    "id",
    "lifetime",
    "frame_locked",
    "metadata",
    "arrows",
    "cubes",
    "spheres",
    "cylinders",
    "lines",
    "triangles",
    "texts",
    "models",
}
LINE_FIELDS = {
    "type",
    "pose",
    "thickness",
    "scale_invariant",
    "points",
    "color",
    "colors",
    "indices",
}
TRIANGLE_FIELDS = {"pose", "points", "color", "colors", "indices"}


def _write_sample_log(path, runs=2, steps=50):
    cfg = load_autopilot_config()
    with McapLogger(
        path, seed=1234, config=cfg, metadata={"ap.extra": {"note": "test", "k": 3}}
    ) as log:
        for r in range(runs):
            run = log.run(r)
            track = np.cumsum(np.full((5, 2), 10.0), axis=0)
            run.info(0.0, target_speed_ms=12.0, waypoints_xy=track, angle_span_deg=60.0)
            run.track(0.0, track)
            run.hull(0.0, np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.5]]), np.array([[0, 1, 2]]))
            for k in range(steps):
                t = 0.1 * k
                run.pose(t, np.array([t, r, 0.0]), [math.cos(0.1), 0.0, 0.0, math.sin(0.1)])
                run.state(
                    t,
                    cte_m=0.1 * math.sin(k),
                    speed_ms=10.0,
                    waypoints_passed=k // 10,
                    drive_rpm=np.array([2000.0, 2010.0]),
                    drive_angle_rad=[0.01, -0.01],
                    wind_speed_ms=5.0,
                )
            run.fix(1.0, 57.7, 11.97, 0.0)
            run.event(2.0, "waypoint passed")
            run.end(5.0, "finished", 4)
        log.log_json("/wind", 0.5, {"speed_ms": 3.0, "direction_rad": 1.0})


def test_log_opens_and_every_channel_names_a_schema(tmp_path):
    path = tmp_path / "run.mcap"
    _write_sample_log(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 2 * (1 + 1 + 1 + 100 + 1 + 1 + 2) + 1
        topics = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert channel.message_encoding == "json"
            assert schema.encoding == "jsonschema"
            jsonschema.Draft202012Validator.check_schema(json.loads(schema.data))
            assert schema.name in FOXGLOVE_FIELDS or schema.name.startswith("ap.")
        assert topics["/run/0/pose"].name == "foxglove.FrameTransform"
        assert topics["/run/1/scene"].name == "foxglove.SceneUpdate"
        assert topics["/run/1/hull"].name == "foxglove.SceneUpdate"
        assert topics["/run/0/fix"].name == "foxglove.LocationFix"
        assert topics["/run/0/log"].name == "foxglove.Log"
        assert topics["/run/0/state"].name == "ap.state"
        # Each message validates against its channel's schema, and carries its own timestamp.
        count, validators = 0, {}
        for schema, _channel, message in reader.iter_messages():
            body = json.loads(message.data)
            if schema.id not in validators:
                validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
            validators[schema.id].validate(body)
            stamp_ns = body["timestamp"]["sec"] * 10**9 + body["timestamp"]["nsec"]
            assert message.log_time == message.publish_time == stamp_ns
            count += 1
        assert count == summary.statistics.message_count


def test_foxglove_schemas_have_foxglove_field_names(tmp_path):
    path = tmp_path / "run.mcap"
    _write_sample_log(path, runs=1, steps=2)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {s.name: json.loads(s.data) for s in summary.schemas.values()}
    for name, fields in FOXGLOVE_FIELDS.items():
        assert set(schemas[name]["properties"]) == fields, name
    frame = schemas["foxglove.FrameTransform"]["properties"]
    assert set(frame["translation"]["properties"]) == set("xyz")
    assert set(frame["rotation"]["properties"]) == set("xyzw")
    assert set(frame["timestamp"]["properties"]) == {"sec", "nsec"}
    entity = schemas["foxglove.SceneUpdate"]["properties"]["entities"]["items"]["properties"]
    assert set(entity) == SCENE_ENTITY_FIELDS
    assert set(entity["lines"]["items"]["properties"]) == LINE_FIELDS
    assert set(entity["triangles"]["items"]["properties"]) == TRIANGLE_FIELDS
    levels = {
        o["title"]: o["const"] for o in schemas["foxglove.Log"]["properties"]["level"]["oneOf"]
    }
    assert levels == {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}


def test_pose_and_metadata_content(tmp_path):
    path = tmp_path / "run.mcap"
    _write_sample_log(path, runs=1, steps=3)
    with open(path, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        poses = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/run/0/pose"])]
    assert meta["ap.versions"]["mcap"] == version("mcap")
    assert meta["ap.run"]["seed"] == "1234"
    shipped_kd = load_autopilot_config().pid.kd_run_deg_s_per_m
    assert json.loads(meta["ap.config"]["pid"])["kd_run_deg_s_per_m"] == shipped_kd
    assert meta["ap.extra"] == {"note": "test", "k": "3"}
    last = poses[-1]
    assert last["parent_frame_id"] == "world" and last["child_frame_id"] == "boat_0"
    assert last["translation"] == {"x": 0.2, "y": 0.0, "z": 0.0}
    assert last["rotation"]["w"] == pytest.approx(math.cos(0.1))
    assert last["timestamp"] == {"sec": 0, "nsec": 200_000_000}


def _messages_readable_now(path):
    """Messages a forward reader gets from a file still being written (it ends without a footer)."""
    out = []
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Message):
                    out.append(json.loads(record.data))
        except EndOfFile:
            pass
    return out


def test_open_chunk_reaches_the_file_within_the_flush_interval(tmp_path):
    path = tmp_path / "live.mcap"
    log = McapLogger(path, log_config=LogConfig(flush_interval_s=0.2))
    try:
        log.run(0).state(0.0, cte_m=1.5, speed_ms=3.0, waypoints_passed=0)
        assert _messages_readable_now(path) == []  # still in the in-memory chunk
        time.sleep(0.6)
        got = _messages_readable_now(path)  # flushed by the background thread
        assert [m["cte_m"] for m in got] == [1.5]
    finally:
        log.close()


def test_bad_input_is_named(tmp_path):
    with McapLogger(tmp_path / "bad.mcap") as log:
        with pytest.raises(ValueError, match="run id"):
            log.run("a/b")
        with pytest.raises(ValueError, match="log times"):
            log.run(0).state(-1.0, cte_m=0.0, speed_ms=0.0, waypoints_passed=0)
        with pytest.raises(ValueError, match="Out of range float"):
            log.log_json("/x", 0.0, {"v": math.nan})
        with pytest.raises(ValueError, match="level"):
            log.run(0).event(0.0, "x", level="LOUD")
        with pytest.raises(ValueError, match="Foxglove schema"):
            log.log_foxglove("/x", "foxglove.Nope", 0.0, {})
        with pytest.raises(TypeError, match="cannot log"):
            log.log_json("/x", 0.0, {"v": object()})
    with pytest.raises(RuntimeError, match="closed"):
        log.log_json("/x", 0.0, {"v": 1})
    with pytest.raises(OSError, match="cannot open log file"):
        McapLogger(tmp_path / "no_such_dir" / "x.mcap")
