"""The lane and vertex caps live in the upload schema itself: an array over its cap, or full of bad
items, costs one error, not one per item (a 3 KB gzip body of a million empty lanes once kept the
server busy for a minute building millions of error entries)."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from cloud_api.errors import InvalidInput
from cloud_api.schemas.uploads import EncodedPolyline, PlainPolyline, UploadIn, capped_upload_model
from cloud_api.services.ingest import parse_upload
from cloud_api.services.upload_rules import Limits
from tests.uploads import dumps, upload

LIMITS = Limits(max_lanes=64, max_vertices=20_000, max_total_vertices=200_000, max_clock_skew_s=300)


def _errors(body: bytes) -> list[dict]:
    with pytest.raises(ValidationError) as exc:
        capped_upload_model(LIMITS.max_lanes, LIMITS.max_vertices).model_validate_json(body)
    return exc.value.errors()


def test_a_million_empty_lanes_cost_one_error():
    body = json.loads(dumps(upload("veh-1")))
    text = json.dumps({**body, "lanes": []}).replace('"lanes": []', '"lanes": [' + ",".join(["{}"] * 1_000_000) + "]")
    (error,) = _errors(text.encode())  # the length is checked before the items
    assert error["loc"] == ("lanes",) and error["type"] == "too_long" and error["ctx"]["max_length"] == 64


def test_bad_items_stop_at_the_first():
    body = upload("veh-1", lanes=2)
    for lane in body["lanes"]:
        lane["left_boundary"]["coordinates"] = [["", "", ""]] * 15_000  # under the cap, every one bad
    errors = _errors(dumps(body))
    assert len(errors) == 6  # the first vertex's three values, in each lane
    assert {e["loc"][:6] for e in errors} == {("lanes", k, "left_boundary", "plain", "coordinates", 0) for k in (0, 1)}


def test_a_polyline_over_the_vertex_cap_is_refused_by_the_schema():
    body = upload("veh-1")
    body["lanes"][0]["right_boundary"]["coordinates"] = [[1.0, 2.0, 3.0]] * 20_001
    with pytest.raises(InvalidInput) as exc:
        parse_upload(dumps(body), "json", LIMITS)
    assert exc.value.message == "body.lanes.0.right_boundary.coordinates: 20001 vertices exceed the cap of 20000"


def test_a_bad_encoded_polyline_hears_what_is_wrong_with_it():
    """Not that plain coordinates are missing (the untagged union's first error), and no schema class
    names in the location."""
    body = upload("veh-1")
    body["lanes"][0]["left_boundary"] = {"encoding": "delta-varint-e7", "data": "ab+c/"}
    with pytest.raises(InvalidInput) as exc:
        parse_upload(dumps(body), "json", LIMITS)
    assert exc.value.message == "body.lanes.0.left_boundary.data: String should match pattern '^[A-Za-z0-9_=-]+$'"
    msg = exc.value.message.split(": ", 1)[1]
    assert exc.value.details == [{"loc": ["body", "lanes", 0, "left_boundary", "data"], "msg": msg}]
    body["lanes"][0]["left_boundary"] = {"encoding": "zstd", "data": "AAAA"}
    with pytest.raises(InvalidInput) as exc:
        parse_upload(dumps(body), "json", LIMITS)
    assert exc.value.message.startswith("body.lanes.0.left_boundary.encoding: Input should be 'delta-varint-e7'")


def test_capped_models_are_the_wire_schema():
    """Within the caps they parse what UploadIn parses, into its classes (the rules check by class)."""
    body = upload("veh-1", lanes=3)
    parsed = parse_upload(dumps(body), "json", LIMITS)
    plain = UploadIn.model_validate_json(dumps(body))
    assert isinstance(parsed, UploadIn) and parsed.model_dump() == plain.model_dump()
    assert all(isinstance(lane.left_boundary, PlainPolyline) for lane in parsed.lanes)
    body["lanes"][0]["left_boundary"] = {"encoding": "delta-varint-e7", "data": "AAAA"}
    assert isinstance(parse_upload(dumps(body), "json", LIMITS).lanes[0].left_boundary, EncodedPolyline)
    assert capped_upload_model(64, 20_000) is capped_upload_model(64, 20_000)  # built once per limits
