"""JSON schemas of the Foxglove well-known messages the logs use, built from small parts.

Foxglove Studio recognises a channel by its schema name (``foxglove.FrameTransform``, ...) with
``jsonschema`` schema encoding and ``json`` message encoding. The schemas below follow Foxglove's
published definitions field by field (names, JSON types, enum values): FrameTransform, LocationFix,
Log and SceneUpdate (with all its primitive kinds). They are assembled from shared pieces (time,
Vector3, Quaternion, Pose, Color, Point3) so every occurrence of a type is identical.
"""

from __future__ import annotations

import json
from typing import Any

Schema = dict[str, Any]

LOG_LEVELS = {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
"""foxglove.LogLevel values."""

LINE_TYPES = {"LINE_STRIP": 0, "LINE_LOOP": 1, "LINE_LIST": 2}
"""foxglove.LineType values."""


def _num(description: str) -> Schema:
    return {"type": "number", "description": description}


def _str(description: str) -> Schema:
    return {"type": "string", "description": description}


def _bool(description: str) -> Schema:
    return {"type": "boolean", "description": description}


def _obj(title: str | None, description: str, properties: dict[str, Schema]) -> Schema:
    out: Schema = {"title": title} if title else {}
    out.update({"description": description, "type": "object", "properties": properties})
    return out


def _array(items: Schema, description: str) -> Schema:
    return {"type": "array", "items": items, "description": description}


def _enum(title: str, description: str, values: dict[str, int]) -> Schema:
    return {
        "title": title,
        "description": description,
        "oneOf": [{"title": name, "const": value} for name, value in values.items()],
    }


def _time(description: str) -> Schema:
    return {
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
        },
        "description": description,
    }


def _duration(description: str) -> Schema:
    return {
        "type": "object",
        "title": "duration",
        "properties": {
            "sec": {"type": "integer"},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
        },
        "description": description,
    }


def _vector3(description: str) -> Schema:
    return _obj(
        "foxglove.Vector3", description, {axis: _num(f"{axis} coordinate length") for axis in "xyz"}
    )


def _point3(description: str) -> Schema:
    return _obj(
        "foxglove.Point3",
        description,
        {axis: _num(f"{axis} coordinate position") for axis in "xyz"},
    )


def _quaternion(description: str) -> Schema:
    return _obj("foxglove.Quaternion", description, {c: _num(f"{c} value") for c in "xyzw"})


def _pose(description: str) -> Schema:
    return _obj(
        "foxglove.Pose",
        description,
        {
            "position": _vector3("Point denoting position in 3D space"),
            "orientation": _quaternion("Quaternion denoting orientation in 3D space"),
        },
    )


def _color(description: str) -> Schema:
    names = {"r": "Red", "g": "Green", "b": "Blue", "a": "Alpha"}
    return _obj(
        "foxglove.Color",
        description,
        {c: _num(f"{name} value between 0 and 1") for c, name in names.items()},
    )


def _indices() -> Schema:
    return _array(
        {"type": "integer", "minimum": 0}, "Indices into the `points` and `colors` attribute arrays"
    )


def _scene_entity() -> Schema:
    sized = {"size": _vector3("Size along each axis"), "color": _color("Color")}
    primitives = {
        "arrows": _obj(
            "foxglove.ArrowPrimitive",
            "A primitive representing an arrow",
            {
                "pose": _pose("Position of the arrow's tail and orientation of the arrow"),
                "shaft_length": _num("Length of the arrow shaft"),
                "shaft_diameter": _num("Diameter of the arrow shaft"),
                "head_length": _num("Length of the arrow head"),
                "head_diameter": _num("Diameter of the arrow head"),
                "color": _color("Color of the arrow"),
            },
        ),
        "cubes": _obj(
            "foxglove.CubePrimitive",
            "A primitive representing a cube",
            {"pose": _pose("Position of the center of the cube"), **sized},
        ),
        "spheres": _obj(
            "foxglove.SpherePrimitive",
            "A primitive representing a sphere",
            {"pose": _pose("Position of the center of the sphere"), **sized},
        ),
        "cylinders": _obj(
            "foxglove.CylinderPrimitive",
            "A primitive representing a cylinder",
            {
                "pose": _pose("Position of the center of the cylinder"),
                "size": _vector3("Size of the cylinder's bounding box"),
                "bottom_scale": _num("0-1, ratio of the bottom face diameter to the bounding box"),
                "top_scale": _num("0-1, ratio of the top face diameter to the bounding box"),
                "color": _color("Color of the cylinder"),
            },
        ),
        "lines": _obj(
            "foxglove.LinePrimitive",
            "A series of points connected by lines",
            {
                "type": _enum(
                    "foxglove.LineType", "Drawing primitive to use for lines", LINE_TYPES
                ),
                "pose": _pose("Origin of lines relative to reference frame"),
                "thickness": _num("Line thickness"),
                "scale_invariant": _bool(
                    "Whether `thickness` is in screen pixels (true) or world units"
                ),
                "points": _array(
                    _point3("A point representing a position in 3D space"), "Points along the line"
                ),
                "color": _color("Solid color to use for the whole line"),
                "colors": _array(_color("A color in RGBA format"), "Per-point colors"),
                "indices": _indices(),
            },
        ),
        "triangles": _obj(
            "foxglove.TriangleListPrimitive",
            "A set of triangles",
            {
                "pose": _pose("Origin of triangles relative to reference frame"),
                "points": _array(
                    _point3("A point representing a position in 3D space"),
                    "Vertices to use for triangles, interpreted as a list of triples",
                ),
                "color": _color("Solid color to use for the whole shape"),
                "colors": _array(_color("A color in RGBA format"), "Per-vertex colors"),
                "indices": _indices(),
            },
        ),
        "texts": _obj(
            "foxglove.TextPrimitive",
            "A primitive representing a text label",
            {
                "pose": _pose("Position of the center of the text box and orientation of the text"),
                "billboard": _bool("Whether the text always faces the camera"),
                "font_size": _num("Font size (height of one line of text)"),
                "scale_invariant": _bool("Whether `font_size` is in screen pixels (true)"),
                "color": _color("Color of the text"),
                "text": _str("Text"),
            },
        ),
        "models": _obj(
            "foxglove.ModelPrimitive",
            "A 3D model from a URL or embedded data",
            {
                "pose": _pose("Origin of model relative to reference frame"),
                "scale": _vector3("Scale factor to apply to the model along each axis"),
                "color": _color(
                    "Solid color to use for the whole model if `override_color` is true"
                ),
                "override_color": _bool("Whether to use `color` instead of embedded materials"),
                "url": _str("URL pointing to model file"),
                "media_type": _str("Media type of embedded model"),
                "data": {
                    "type": "string",
                    "contentEncoding": "base64",
                    "description": "Embedded model",
                },
            },
        ),
    }
    return _obj(
        "foxglove.SceneEntity",
        "A visual element in a 3D scene",
        {
            "timestamp": _time("Timestamp of the entity"),
            "frame_id": _str("Frame of reference"),
            "id": _str("Identifier for the entity"),
            "lifetime": _duration("Length of time after which the entity is automatically removed"),
            "frame_locked": _bool("Whether the entity follows the frame `frame_id` as it moves"),
            "metadata": _array(
                _obj(
                    "foxglove.KeyValuePair",
                    "A key with its associated value",
                    {"key": _str("Key"), "value": _str("Value")},
                ),
                "Additional user-provided metadata associated with the entity",
            ),
            **{
                name: _array(item, f"{name.capitalize()} primitives")
                for name, item in primitives.items()
            },
        },
    )


def _top(name: str, description: str, properties: dict[str, Schema]) -> Schema:
    return {"title": name, "description": description, "type": "object", "properties": properties}


FRAME_TRANSFORM = _top(
    "foxglove.FrameTransform",
    "A transform between two reference frames in 3D space",
    {
        "timestamp": _time("Timestamp of transform"),
        "parent_frame_id": _str("Name of the parent frame"),
        "child_frame_id": _str("Name of the child frame"),
        "translation": _vector3("Translation component of the transform"),
        "rotation": _quaternion("Rotation component of the transform"),
    },
)

LOCATION_FIX = _top(
    "foxglove.LocationFix",
    "A navigation satellite fix",
    {
        "timestamp": _time("Timestamp of the message"),
        "frame_id": _str("Frame for the sensor"),
        "latitude": _num("Latitude in degrees"),
        "longitude": _num("Longitude in degrees"),
        "altitude": _num("Altitude in meters"),
        "position_covariance": {
            "type": "array",
            "items": {"type": "number"},
            "minItems": 9,
            "maxItems": 9,
            "description": "Position covariance (m^2), ENU",
        },
        "position_covariance_type": _enum(
            "foxglove.PositionCovarianceType",
            "Type of `position_covariance`",
            {"UNKNOWN": 0, "APPROXIMATED": 1, "DIAGONAL_KNOWN": 2, "KNOWN": 3},
        ),
    },
)

LOG = _top(
    "foxglove.Log",
    "A log message",
    {
        "timestamp": _time("Timestamp of log message"),
        "level": _enum("foxglove.LogLevel", "Log level", LOG_LEVELS),
        "message": _str("Log message"),
        "name": _str("Process or node name"),
        "file": _str("Filename"),
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"},
    },
)

SCENE_UPDATE = _top(
    "foxglove.SceneUpdate",
    "An update to the entities displayed in a 3D scene",
    {
        "deletions": _array(
            _obj(
                "foxglove.SceneEntityDeletion",
                "Command to remove entities",
                {
                    "timestamp": _time("Timestamp of the deletion"),
                    "type": _enum(
                        "foxglove.SceneEntityDeletionType",
                        "Type of deletion action to perform",
                        {"MATCHING_ID": 0, "ALL": 1},
                    ),
                    "id": _str("Identifier which must match if `type` is `MATCHING_ID`."),
                },
            ),
            "Scene entities to delete",
        ),
        "entities": _array(_scene_entity(), "Scene entities to add or replace"),
    },
)

WELL_KNOWN: dict[str, Schema] = {
    s["title"]: s for s in (FRAME_TRANSFORM, LOCATION_FIX, LOG, SCENE_UPDATE)
}
"""Schema name -> JSON schema, for the Foxglove messages the logs write."""


def schema_bytes(schema: Schema) -> bytes:
    """The schema as the UTF-8 JSON an MCAP schema record holds."""
    return json.dumps(schema, separators=(",", ":")).encode()
