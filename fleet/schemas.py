"""JSON Schemas (draft 2020-12) of what the MCAP log holds: one per message kind, plus the Foxglove ones.

The message schemas are built from the same field table that ``fleet.messages`` checks with, so the log's
schema cannot drift from the decoder. Rules JSON Schema cannot say are checked by the decoder only: a plan's
eta and nu have one row per entry of ``times``, and ``times`` strictly increases; a clock's ``ids`` and ``env``
come together, with one row per id, each within ``messages.ENV_LIMITS``.

The Foxglove schemas keep Foxglove's names and field layout (``@foxglove/schemas``) but list only the fields the
logger writes; Foxglove picks its 3D renderers by the schema name.
"""

from __future__ import annotations

from typing import Any, Mapping

from fleet.messages import KINDS, VERSION

DRAFT = "https://json-schema.org/draft/2020-12/schema"
FRAME_TRANSFORM = "foxglove.FrameTransform"
SCENE_UPDATE = "foxglove.SceneUpdate"


def schema_name(kind: str) -> str:
    """The MCAP schema name of a message kind, e.g. ``auvfleet.state``."""
    return f"auvfleet.{kind}"


def _object(properties: Mapping[str, Any], optional: tuple[str, ...] = (), **extra: Any) -> dict[str, Any]:
    return {"type": "object", "properties": dict(properties),
            "required": [name for name in properties if name not in optional],
            "additionalProperties": False, **extra}


def message_schema(kind: str) -> dict[str, Any]:
    """The schema of ``fleet.messages.to_json`` output for one kind."""
    fields = KINDS[kind]
    properties = {"v": {"const": VERSION}, "kind": {"const": kind},
                  **{name: dict(f.schema) for name, f in fields.items()}}
    optional = tuple(name for name, f in fields.items() if not f.required)
    return {"$schema": DRAFT, "title": schema_name(kind), **_object(properties, optional)}


def _numbers(*names: str) -> dict[str, Any]:
    return _object({name: {"type": "number"} for name in names})


_TIME = _object({"sec": {"type": "integer", "minimum": 0},
                 "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
_DURATION = _object({"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}})
_VECTOR3 = _numbers("x", "y", "z")
_QUATERNION = _numbers("x", "y", "z", "w")
_COLOR = _numbers("r", "g", "b", "a")
_POSE = _object({"position": _VECTOR3, "orientation": _QUATERNION})

_CYLINDER = _object({"pose": _POSE, "size": _VECTOR3, "bottom_scale": {"type": "number"},
                     "top_scale": {"type": "number"}, "color": _COLOR}, title="foxglove.CylinderPrimitive")
_TEXT = _object({"pose": _POSE, "billboard": {"type": "boolean"}, "font_size": {"type": "number"},
                 "scale_invariant": {"type": "boolean"}, "color": _COLOR, "text": {"type": "string"}},
                title="foxglove.TextPrimitive")
_ENTITY = _object({"timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
                   "lifetime": _DURATION, "frame_locked": {"type": "boolean"},
                   "cylinders": {"type": "array", "items": _CYLINDER},
                   "texts": {"type": "array", "items": _TEXT}}, title="foxglove.SceneEntity")
_DELETION = _object({"timestamp": _TIME, "type": {"enum": [0, 1]}, "id": {"type": "string"}},
                    title="foxglove.SceneEntityDeletion")

FOXGLOVE: dict[str, dict[str, Any]] = {
    FRAME_TRANSFORM: {"$schema": DRAFT, "title": FRAME_TRANSFORM,
                      **_object({"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                                 "child_frame_id": {"type": "string"}, "translation": _VECTOR3,
                                 "rotation": _QUATERNION})},
    SCENE_UPDATE: {"$schema": DRAFT, "title": SCENE_UPDATE,
                   **_object({"deletions": {"type": "array", "items": _DELETION},
                              "entities": {"type": "array", "items": _ENTITY}})},
}

# Every schema the logger may register, by MCAP schema name. A tick is logged as its parts, each on its own
# kind's topic (fleet.supervisor), so there is no tick schema: the log refuses a tick key.
SCHEMAS: dict[str, dict[str, Any]] = {**{schema_name(kind): message_schema(kind) for kind in KINDS if kind != "tick"},
                                      **FOXGLOVE}
