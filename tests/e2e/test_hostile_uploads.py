"""A corpus of malformed and hostile uploads, through real HTTP into real PostGIS.

Every case must get a 4xx with a JSON error that names the problem, never a 5xx, and nothing of
any of them may be stored.
"""

from __future__ import annotations

import base64
import gzip
import json
import re
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

import psycopg
import pytest

from tests import live, pg
from tests.uploads import DELETE, dumps, line, to_kml, upload, variant

pytestmark = [pytest.mark.e2e, pytest.mark.postgis]

VEHICLE = "veh-hostile"
JSON_CT = "application/json"
KML_CT = "application/vnd.google-earth.kml+xml"


@dataclass
class Req:
    body: bytes
    content_type: str | None = JSON_CT
    headers: dict[str, str] | None = None
    token: str | None = "vehicle"  # "vehicle", "other", "operator", "unknown", None, or a raw header value
    key: str | None = "auto"


@dataclass
class Case:
    name: str
    build: Callable[[], Req]
    status: set[int]
    says: str  # a word the error message or details must contain (case-insensitive)


def base() -> dict[str, Any]:
    return upload(VEHICLE, lanes=2)


def j(path: list[Any], value: Any) -> Callable[[], Req]:
    return lambda: Req(dumps(variant(base(), path, value)))


def started_after_ended() -> Req:
    # Relative to the base body's own times (an hour ago): a fixed date stops being "after" as days pass.
    body = base()
    ended = datetime.fromisoformat(body["ended_at"].replace("Z", "+00:00"))
    body["started_at"] = (ended + timedelta(minutes=1)).isoformat().replace("+00:00", "Z")
    return Req(dumps(body))


def raw_json(text: str) -> Callable[[], Req]:
    return lambda: Req(text.encode())


def kml(text: str) -> Callable[[], Req]:
    return lambda: Req(text.encode(), KML_CT)


def encoded(data: str) -> Callable[[], Req]:
    return j(["lanes", 0, "left_boundary"], {"encoding": "delta-varint-e7", "data": data})


KML_HEAD = '<?xml version="1.0"?>'
BILLION_LAUGHS = KML_HEAD + (
    '<!DOCTYPE kml [<!ENTITY a "lol"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">'
    '<!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;"><!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;">]>'
    '<kml xmlns="http://www.opengis.net/kml/2.2"><Document><name>&d;</name></Document></kml>'
)
QUADRATIC = (
    KML_HEAD
    + f'<!DOCTYPE kml [<!ENTITY x "{"A" * 50_000}">]><kml><Document><name>{"&x;" * 2000}</name></Document></kml>'
)
XXE = (
    KML_HEAD
    + '<!DOCTYPE kml [<!ENTITY xxe SYSTEM "file:///etc/passwd">]><kml><Document><name>&xxe;</name></Document></kml>'
)
XXE_PARAM = KML_HEAD + '<!DOCTYPE kml [<!ENTITY % p SYSTEM "http://127.0.0.1:1/x.dtd"> %p;]><kml><Document/></kml>'
DTD_ONLY = KML_HEAD + '<!DOCTYPE kml SYSTEM "http://example.com/kml.dtd"><kml><Document/></kml>'


def kml_variant(old: str, new: str) -> Callable[[], Req]:
    def build() -> Req:
        body = base()
        for lane in body["lanes"]:
            lane["trajectory"] = None
        return Req(to_kml(body).replace(old.encode(), new.encode(), 1), KML_CT)

    return build


def kml_started_at(value: str) -> Callable[[], Req]:
    """The KML form with ``started_at`` replaced (its value is today's, so not known in advance)."""

    def build() -> Req:
        text = to_kml(base()).decode()
        text = re.sub(r'(<Data name="started_at"><value>)[^<]*', lambda m: m.group(1) + value, text, count=1)
        return Req(text.encode(), KML_CT)

    return build


def gzip_bomb() -> Req:
    return Req(gzip.compress(b"0" * 200_000_000, compresslevel=9), JSON_CT, {"Content-Encoding": "gzip"})


def million_vertices_gzip() -> Req:
    body = variant(base(), ["lanes", 0, "left_boundary"], {"coordinates": [[-76.94, 40.235, 100.0]] * 1_000_000})
    return Req(gzip.compress(dumps(body)), JSON_CT, {"Content-Encoding": "gzip"})


def million_vertices_encoded() -> Req:
    data = base64.urlsafe_b64encode(b"\x02\x02\x00" * 1_000_000).decode()
    body = variant(base(), ["lanes", 0, "left_boundary"], {"encoding": "delta-varint-e7", "data": data})
    return Req(gzip.compress(dumps(body)), JSON_CT, {"Content-Encoding": "gzip"})


def empty_lanes_gzip() -> Req:
    """A few KB on the wire: refused by the lane cap before any lane is looked at (it once took a minute
    and gigabytes to list every empty lane's missing fields)."""
    body = dumps(variant(base(), ["lanes"], [{}] * 300_000))
    return Req(gzip.compress(body), JSON_CT, {"Content-Encoding": "gzip"})


def with_token(token: str | None) -> Callable[[], Req]:
    return lambda: Req(dumps(base()), token=token)


def nested(depth: int) -> Callable[[], Req]:
    return raw_json("[" * depth + "]" * depth)


CASES: list[Case] = [
    # --- XML attacks and broken KML
    Case("kml billion laughs", kml(BILLION_LAUGHS), {400}, "dtd"),
    Case("kml quadratic blowup", kml(QUADRATIC), {400}, "dtd"),
    Case("kml xxe file", kml(XXE), {400}, "dtd"),
    Case("kml xxe parameter entity", kml(XXE_PARAM), {400}, "dtd"),
    Case("kml external dtd", kml(DTD_ONLY), {400}, "dtd"),
    Case("kml malformed xml", kml("<kml><Document></kml>"), {400}, "xml"),
    Case("kml wrong root", kml('<gpx xmlns="http://www.topografix.com/GPX/1/1"/>'), {422}, "kml"),
    Case(
        "kml unknown data field",
        kml_variant('<Data name="drive_id">', '<Data name="colour">'),
        {422},
        "colour",
    ),
    Case(
        "kml unknown placemark",
        kml_variant("<name>left_boundary</name>", "<name>middle</name>"),
        {422},
        "placemark",
    ),
    Case(
        "kml non-numeric coordinate",
        kml_variant("<coordinates>", "<coordinates>east,north,0 "),
        {422},
        "number",
    ),
    Case(
        "kml missing boundary",
        kml_variant("<name>right_boundary</name>", "<name>trajectory</name>"),
        {422},
        "right_boundary",
    ),
    Case(
        "kml lane id not a number",
        kml_variant('<Data name="lane_id"><value>1', '<Data name="lane_id"><value>one'),
        {422},
        "lane_id",
    ),
    # Numbers as the JSON form writes them: Python's int() and float() also took these.
    Case(
        "kml lane id with an underscore",
        kml_variant('<Data name="lane_id"><value>1', '<Data name="lane_id"><value>1_0'),
        {422},
        "lane_id",
    ),
    Case(
        "kml lane id in arabic-indic digits",
        kml_variant('<Data name="lane_id"><value>1', '<Data name="lane_id"><value>\u0661'),
        {422},
        "lane_id",
    ),
    Case(
        "kml coordinate with an underscore",
        kml_variant("<coordinates>", "<coordinates>1_1.5,40.2,0 "),
        {422},
        "number",
    ),
    Case("kml started_at as an epoch number", kml_started_at("1734567890"), {422}, "started_at"),
    Case("kml utf-16", lambda: Req(to_kml(base()).decode().encode("utf-16"), KML_CT), {400, 422}, "xml"),
    # --- compression
    Case("gzip bomb", gzip_bomb, {413}, "inflate"),
    Case(
        "gzip truncated",
        lambda: Req(gzip.compress(dumps(base()))[:-20], JSON_CT, {"Content-Encoding": "gzip"}),
        {400},
        "gzip",
    ),
    Case(
        "gzip header but plain body",
        lambda: Req(dumps(base()), JSON_CT, {"Content-Encoding": "gzip"}),
        {400},
        "gzip",
    ),
    Case(
        "unknown content-encoding",
        lambda: Req(dumps(base()), JSON_CT, {"Content-Encoding": "br"}),
        {415},
        "encoding",
    ),
    Case("million vertices gzipped", million_vertices_gzip, {413}, "inflate"),
    Case("million vertices encoded", million_vertices_encoded, {422}, "cap"),
    Case("300 000 empty lanes", empty_lanes_gzip, {422}, "300000 lanes exceed the cap of 64"),
    # --- size and media type
    Case("oversized body", lambda: Req(b" " * 3_000_000 + dumps(base())), {413}, "cap"),
    Case(
        "million vertices plain",
        j(["lanes", 0, "left_boundary", "coordinates"], [[-76.94, 40.235, 100.0]] * 1_000_000),
        {413},
        "cap",
    ),
    Case(
        "too many vertices for one polyline",
        j(["lanes", 0, "left_boundary", "coordinates"], line(0, n=20_001)),
        {422},
        "cap",
    ),
    Case(
        "too many lanes",
        lambda: Req(dumps(upload(VEHICLE, lanes=1) | {"lanes": upload(VEHICLE, lanes=1)["lanes"] * 65})),
        {422},
        "lanes",
    ),
    Case("text/plain", lambda: Req(dumps(base()), "text/plain"), {415}, "content-type"),
    Case("no content type", lambda: Req(dumps(base()), None), {415}, "content-type"),
    Case("form encoded", lambda: Req(b"a=1", "application/x-www-form-urlencoded"), {415}, "content-type"),
    # --- JSON syntax
    Case("truncated json", lambda: Req(dumps(base())[:-40]), {400}, "json"),
    Case("empty body", raw_json(""), {400}, "json"),
    Case("nan literal", lambda: Req(dumps(base()).replace(b"0.9", b"NaN", 1)), {400, 422}, "finite"),
    Case("infinity literal", lambda: Req(dumps(base()).replace(b"0.9", b"Infinity", 1)), {400, 422}, "finite"),
    Case(
        "number overflowing to inf",
        lambda: Req(dumps(base()).replace(b"100.0", b"1e400", 1)),
        {400, 422},
        "finite",
    ),
    Case("deeply nested", nested(100_000), {400, 422}, "json"),
    Case("top-level array", raw_json("[1, 2, 3]"), {422}, "object"),
    Case("null bytes", lambda: Req(b"\x00" * 100), {400}, "json"),
    # --- structure and types
    Case("empty lanes", j(["lanes"], []), {422}, "lanes"),
    Case("missing lanes", j(["lanes"], DELETE), {422}, "lanes"),
    Case("unknown top-level field", j(["extra"], 1), {422}, "extra"),
    Case("unknown lane field", j(["lanes", 0, "speed"], 30), {422}, "speed"),
    Case("unknown polyline field", j(["lanes", 0, "left_boundary", "crs"], "EPSG:4326"), {422}, "crs"),
    Case("wrong schema", j(["schema"], "lane-upload/2"), {422}, "schema"),
    Case("lane_id as string", j(["lanes", 0, "lane_id"], "1"), {422}, "lane_id"),
    Case("lane_id zero", j(["lanes", 0, "lane_id"], 0), {422}, "lane_id"),
    Case("confidence above one", j(["lanes", 0, "confidence"], 1.5), {422}, "confidence"),
    Case("confidence negative", j(["lanes", 1, "left_confidence"], -0.1), {422}, "left_confidence"),
    Case("lane_count zero", j(["lanes", 0, "lane_count"], 0), {422}, "lane_count"),
    Case("lanes not a list", j(["lanes"], {"0": {}}), {422}, "lanes"),
    Case("line type unknown word", j(["lanes", 0, "left_type"], "zigzag"), {422}, "left_type"),
    Case("boolean as lane id", j(["lanes", 0, "lane_id"], True), {422}, "lane_id"),
    Case(
        "coordinates as strings",
        j(["lanes", 0, "left_boundary", "coordinates"], [["-76.9", "40.2", "0"]] * 2),
        {422},
        "coordinates",
    ),
    Case(
        "two-component vertex",
        j(["lanes", 0, "left_boundary", "coordinates"], [[-76.94, 40.235], [-76.93, 40.235]]),
        {422},
        "coordinates",
    ),
    Case(
        "polyline not an object",
        j(["lanes", 0, "right_boundary"], [[-76.94, 40.235, 0]]),
        {422},
        "right_boundary",
    ),
    Case(
        "unknown encoding",
        j(["lanes", 0, "left_boundary"], {"encoding": "google-p5", "data": "abc"}),
        {422},
        "encoding",
    ),
    Case("drive id empty", j(["drive_id"], ""), {422}, "drive_id"),
    Case("vehicle id with slash", j(["vehicle_id"], "../veh"), {422}, "vehicle_id"),
    Case("road id with control character", j(["lanes", 0, "road_id"], "osm:way/1\n2"), {422}, "road_id"),
    Case("road id too long", j(["lanes", 0, "road_id"], "r" * 201), {422}, "road_id"),
    Case("naive datetime", j(["started_at"], "2026-12-14T10:00:00"), {422}, "started_at"),
    Case("datetime garbage", j(["ended_at"], "yesterday"), {422}, "ended_at"),
    Case("datetime as a unix time in text", j(["started_at"], "1734567890"), {422}, "started_at"),
    # --- rules on values
    Case(
        "longitude out of range",
        j(["lanes", 0, "left_boundary", "coordinates", 3, 0], 200.0),
        {422},
        "longitude",
    ),
    Case(
        "latitude out of range",
        j(["lanes", 1, "right_boundary", "coordinates", 0, 1], -95.0),
        {422},
        "latitude",
    ),
    Case(  # a valid latitude, but beyond the Web Mercator tiles: fused, it would be in no tile
        "latitude beyond the tiles",
        j(["lanes", 0, "left_boundary", "coordinates", 0, 1], 89.99),
        {422},
        "tiles end there",
    ),
    Case("altitude absurd", j(["lanes", 0, "left_boundary", "coordinates", 1, 2], 1e6), {422}, "altitude"),
    Case(
        "single vertex",
        j(["lanes", 0, "left_boundary", "coordinates"], [[-76.94, 40.235, 0.0]]),
        {422},
        "two",
    ),
    Case(
        "identical vertices",
        j(["lanes", 0, "left_boundary", "coordinates"], [[-76.94, 40.235, 0.0]] * 5),
        {422},
        "distinct",
    ),
    Case(
        "teleporting vertex",
        j(["lanes", 0, "left_boundary", "coordinates", 10], [-66.0, 40.235, 100.0]),
        {422},
        "jump",
    ),
    Case("lane_id above lane_count", j(["lanes", 1, "lane_id"], 3), {422}, "lane_count"),
    Case("started after ended", started_after_ended, {422}, "ended_at"),
    Case("far future", j(["ended_at"], "2100-01-01T00:00:00Z"), {422}, "future"),
    Case("before 2000", j(["started_at"], "1999-12-31T23:59:59Z"), {422}, "2000"),
    Case("time_stamp in the future", j(["lanes", 0, "time_stamp"], 4_102_444_800_000), {422}, "future"),
    Case("time_stamp absurd", j(["lanes", 0, "time_stamp"], -(10**18)), {422}, "time"),
    Case("encoded bad alphabet", encoded("abc$%^"), {422}, "data"),
    Case(
        "encoded truncated varint",
        encoded(base64.urlsafe_b64encode(b"\x02\x02\x80").decode()),
        {422},
        "truncated",
    ),
    Case("encoded partial vertex", encoded(base64.urlsafe_b64encode(b"\x02\x02").decode()), {422}, "vertices"),
    Case(
        "encoded out of range",
        encoded(base64.urlsafe_b64encode(b"\xfe\xff\xff\xff\x1f\x02\x00\x02\x02\x00").decode()),
        {422},
        "range",
    ),
    Case(
        "encoded overlong varint",
        encoded(base64.urlsafe_b64encode(b"\xff" * 11 + b"\x01\x02\x02").decode()),
        {422},
        "10 bytes",
    ),
    # --- identity and headers
    Case("another vehicle's id", j(["vehicle_id"], "veh-other"), {403}, "veh-other"),
    Case("no token", with_token(None), {401}, "authorization"),
    Case("unknown token", with_token("unknown"), {401}, "token"),
    Case("basic auth", with_token("Basic dXNlcjpwYXNz"), {401}, "bearer"),
    Case("bearer without token", with_token("Bearer"), {401}, "bearer"),
    Case("operator token cannot upload", with_token("operator"), {403}, "vehicle"),
    Case("no idempotency key", lambda: Req(dumps(base()), key=None), {400}, "idempotency-key"),
    Case("idempotency key too long", lambda: Req(dumps(base()), key="k" * 256), {400}, "idempotency-key"),
    Case(
        "idempotency key with newline escape",
        lambda: Req(dumps(base()), key="a\tb"),
        {400},
        "idempotency-key",
    ),
]


@pytest.fixture(scope="module")
def server(pg_admin_url, template_db, tmp_path_factory):
    name = pg.unique_name("hdmap_hostile")
    url = pg.create_database(pg_admin_url, name, template=template_db)
    api = live.start_api(url, tmp_path_factory.mktemp("hostile"))
    tokens = {"vehicle": api.new_vehicle(VEHICLE), "other": api.new_vehicle("veh-other")}
    yield api, tokens
    api.stop()
    pg.drop_database(pg_admin_url, name)


def _headers(req: Req, api, tokens) -> dict[str, str]:
    h = dict(req.headers or {})
    if req.content_type:
        h["Content-Type"] = req.content_type
    if req.key == "auto":
        h["Idempotency-Key"] = str(uuid.uuid4())
    elif req.key is not None:
        h["Idempotency-Key"] = req.key
    if req.token in tokens:
        h["Authorization"] = f"Bearer {tokens[req.token]}"
    elif req.token == "operator":
        h["Authorization"] = f"Bearer {api.operator_token}"
    elif req.token == "unknown":
        h["Authorization"] = "Bearer hdm_" + "x" * 43
    elif req.token is not None:
        h["Authorization"] = req.token
    return h


def test_corpus_is_large_and_distinct():
    assert len(CASES) >= 80
    assert len({c.name for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_hostile_upload_is_refused_cleanly(server, case):
    api, tokens = server
    req = case.build()
    with api.client() as c:
        r = c.post("/v1/uploads", content=req.body, headers=_headers(req, api, tokens))
    assert r.status_code in case.status, f"{r.status_code}: {r.text[:500]}"
    body = r.json()
    assert set(body) == {"error", "message", "details"}
    said = (body["message"] + " " + json.dumps(body["details"])).lower()
    assert case.says.lower() in said, said[:500]


def test_nothing_of_the_corpus_was_stored(server):
    api, _ = server
    # Runs after the parametrised cases (pytest keeps file order); also meaningful on its own.
    with psycopg.connect(pg.libpq(api.db_url)) as conn:
        counts = conn.execute(
            "SELECT (SELECT count(*) FROM uploads), (SELECT count(*) FROM observations), "
            "(SELECT count(*) FROM fusion_jobs)"
        ).fetchone()
    assert counts == (0, 0, 0)
    assert "Traceback" not in api.log_path.read_text()


def test_a_valid_upload_still_passes_after_the_corpus(server):
    api, tokens = server
    with api.client(tokens["vehicle"]) as c:
        r = c.post("/v1/uploads", content=dumps(base()), headers={"Content-Type": JSON_CT, "Idempotency-Key": "ok-1"})
    assert r.status_code == 201, r.text
