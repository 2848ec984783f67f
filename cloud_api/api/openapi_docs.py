"""Pieces of the OpenAPI document that FastAPI cannot infer: the upload body and the error answers."""

from __future__ import annotations

from typing import Any

from fastapi.openapi.utils import get_openapi

from cloud_api.schemas.errors import ErrorBody
from cloud_api.schemas.uploads import UploadIn

UPLOAD_EXAMPLE: dict[str, Any] = {
    "schema": "lane-upload/1",
    "vehicle_id": "veh-17",
    "drive_id": "d-3f6c0b7e",
    "started_at": "2026-12-14T10:00:00Z",
    "ended_at": "2026-12-14T10:00:31Z",
    "lanes": [
        {
            "time_stamp": 1797242400000,
            "road_id": "osm:way/123456",
            "lane_id": 2,
            "lane_count": 3,
            "confidence": 0.91,
            "left_boundary": {"encoding": "delta-varint-e7", "data": "z4KqmQbgtdeWA8C1A9AP6AcK"},
            "right_boundary": {"coordinates": [[-83.1865, 42.64376, 280.0], [-83.1864, 42.64381, 280.05]]},
            "trajectory": None,
            "left_type": "dashed",
            "right_type": "dashed",
        }
    ],
}

UPLOAD_REQUEST_BODY: dict[str, Any] = {
    "required": True,
    "description": (
        "A lane-upload/1 body as JSON, or the same content as KML (docs/upload-format.md); either may be sent "
        "with Content-Encoding: gzip. Caps (defaults, set by CLOUD_* settings): 2 MiB as sent, 8 MiB after gzip, "
        "64 lanes per upload, 20000 vertices per polyline, 200000 per upload."
    ),
    "content": {
        "application/json": {"schema": {"$ref": "#/components/schemas/UploadIn"}, "example": UPLOAD_EXAMPLE},
        "application/vnd.google-earth.kml+xml": {"schema": {"type": "string"}},
    },
}

_ERROR = {"model": ErrorBody}
ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    400: {**_ERROR, "description": "Malformed request (syntax, headers)"},
    401: {**_ERROR, "description": "Missing, unknown or revoked token"},
    403: {**_ERROR, "description": "The token may not do this"},
    404: {**_ERROR, "description": "Not found"},
    409: {**_ERROR, "description": "Conflict (e.g. an Idempotency-Key reused with another body)"},
    413: {**_ERROR, "description": "Body too large (before or after gzip)"},
    415: {**_ERROR, "description": "Unsupported Content-Type or Content-Encoding"},
    422: {**_ERROR, "description": "The content breaks a rule; details name the field and the reason"},
    429: {**_ERROR, "description": "Over the per-vehicle rate (see Retry-After)"},
    503: {**_ERROR, "description": "The database is unreachable; retry"},
}


def build_openapi(app: Any) -> dict[str, Any]:
    """FastAPI's document plus the upload schema (read from the raw body, so not inferred)."""
    if app.openapi_schema:
        return dict(app.openapi_schema)
    doc = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
    schema = UploadIn.model_json_schema(ref_template="#/components/schemas/{model}", by_alias=True)
    components = doc.setdefault("components", {}).setdefault("schemas", {})
    components.update(schema.pop("$defs", {}))
    components["UploadIn"] = schema
    app.openapi_schema = doc
    return doc


# The upload route reads its headers itself (a missing key is a 400, not FastAPI's 422), so they are
# documented here rather than inferred.
UPLOAD_PARAMETERS: list[dict[str, Any]] = [
    {
        "in": "header",
        "name": "Idempotency-Key",
        "required": True,
        "description": "client-made UUID",
        "schema": {
            "type": "string",
            "minLength": 1,
            "maxLength": 255,
            "pattern": "^[\\x20-\\x7E]+$",
            "description": "client-made UUID; exactly one such header",
        },
    },
    {
        "in": "header",
        "name": "Content-Encoding",
        "required": False,
        "description": "gzip, or identity (the default)",
        "schema": {"type": "string", "title": "Content-Encoding"},
    },
]
