"""Read the KML form of an upload (docs/upload-format.md) into the same structure as the JSON form.

Parsed with defusedxml with DTDs forbidden outright: billion-laughs, quadratic blow-up and XXE all
need a DTD, so no entity is ever expanded, whatever Expat version is installed.
"""

from __future__ import annotations

import math
import re
from typing import Any
from xml.etree.ElementTree import Element, ParseError

from defusedxml import DefusedXmlException
from defusedxml.ElementTree import fromstring

from cloud_api.errors import InvalidInput, MalformedRequest

_NS = re.compile(r"^\{[^}]*\}")
_KML_NAMESPACES = {"", "http://www.opengis.net/kml/2.2", "http://earth.google.com/kml/2.2"}
_UPLOAD_FIELDS = {"schema", "vehicle_id", "drive_id", "started_at", "ended_at"}
_INT_LANE_FIELDS = {"time_stamp", "lane_id", "lane_count", "osm_lane_count"}
_FLOAT_LANE_FIELDS = {"confidence", "left_confidence", "right_confidence"}
_STR_LANE_FIELDS = {"road_id", "left_type", "right_type"}
_POLYLINES = {"left_boundary", "right_boundary", "trajectory"}
# Numbers as XML text: ASCII digits only.  Python's int() and float() also take "1_0", other scripts'
# digits ("١") and "nan", which the JSON form refuses.
_INT = re.compile(r"[+-]?[0-9]{1,19}", re.ASCII)
_FLOAT = re.compile(r"[+-]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][+-]?[0-9]{1,3})?", re.ASCII)


def _local(tag: str) -> tuple[str, str]:
    ns = tag[1 : tag.index("}")] if tag.startswith("{") else ""
    return ns, _NS.sub("", tag)


def _children(el: Element, name: str) -> list[Element]:
    return [c for c in el if _local(c.tag)[1] == name]


def _one(el: Element, name: str, loc: list[str | int]) -> Element:
    found = _children(el, name)
    if len(found) != 1:
        raise InvalidInput(
            f"expected exactly one <{name}>", details=[{"loc": loc, "msg": f"found {len(found)} <{name}>"}]
        )
    return found[0]


def parse_kml(body: bytes) -> dict[str, Any]:
    """The upload as a dict shaped like the JSON body; errors name the element at fault."""
    try:
        root = fromstring(body, forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except DefusedXmlException as exc:
        raise MalformedRequest(
            "KML with a DTD or entity declaration is refused",
            details=[{"loc": ["body"], "msg": type(exc).__name__}],
        ) from exc
    except ParseError as exc:
        raise MalformedRequest("the body is not well-formed XML", details=[{"loc": ["body"], "msg": str(exc)}]) from exc
    ns, name = _local(root.tag)
    if name != "kml" or ns not in _KML_NAMESPACES:
        raise InvalidInput("the root element must be <kml>", details=[{"loc": ["kml"], "msg": f"found <{name}>"}])
    doc = _one(root, "Document", ["kml", "Document"])
    upload: dict[str, Any] = _data(doc, ["Document"], allowed=_UPLOAD_FIELDS)
    lanes = []
    for i, folder in enumerate(_children(doc, "Folder")):
        lanes.append(_lane(folder, ["lanes", i]))
    upload["lanes"] = lanes
    return upload


def _data(el: Element, loc: list[str | int], allowed: set[str]) -> dict[str, Any]:
    found = _children(el, "ExtendedData")
    if not found:
        return {}
    if len(found) > 1:
        raise InvalidInput(
            "more than one <ExtendedData>", details=[{"loc": [*loc, "ExtendedData"], "msg": "duplicate"}]
        )
    out: dict[str, Any] = {}
    for data in _children(found[0], "Data"):
        key = data.get("name", "")
        if key not in allowed:
            raise InvalidInput(
                f"unknown field {key!r}", details=[{"loc": [*loc, key], "msg": "extra fields not permitted"}]
            )
        if key in out:
            raise InvalidInput(f"field {key!r} given twice", details=[{"loc": [*loc, key], "msg": "duplicate"}])
        values = _children(data, "value")
        out[key] = (values[0].text or "").strip() if values else ""
    return out


def _lane(folder: Element, loc: list[str | int]) -> dict[str, Any]:
    raw = _data(folder, loc, allowed=_INT_LANE_FIELDS | _FLOAT_LANE_FIELDS | _STR_LANE_FIELDS)
    lane: dict[str, Any] = {}
    for key, text in raw.items():
        lane[key] = _convert(key, text, [*loc, key])
    lane.setdefault("lane_count", None)
    for j, placemark in enumerate(_children(folder, "Placemark")):
        names = _children(placemark, "name")
        pname = (names[0].text or "").strip() if names else ""
        if pname not in _POLYLINES:
            raise InvalidInput(
                f"unknown placemark {pname!r}",
                details=[
                    {
                        "loc": [*loc, "Placemark", j],
                        "msg": "expected left_boundary, right_boundary or trajectory",
                    }
                ],
            )
        if pname in lane:
            raise InvalidInput(f"placemark {pname!r} given twice", details=[{"loc": [*loc, pname], "msg": "duplicate"}])
        line = _one(placemark, "LineString", [*loc, pname, "LineString"])
        coords = _one(line, "coordinates", [*loc, pname, "coordinates"])
        lane[pname] = {"coordinates": _coordinates(coords.text or "", [*loc, pname, "coordinates"])}
    return lane


def _convert(key: str, text: str, loc: list[str | int]) -> Any:
    if key == "lane_count" and text == "":
        return None
    if key in _INT_LANE_FIELDS:
        if not _INT.fullmatch(text):
            raise _not_a_number(key, text, loc, "an integer in ASCII digits")
        return int(text)
    if key in _FLOAT_LANE_FIELDS:
        if not _FLOAT.fullmatch(text):
            raise _not_a_number(key, text, loc, "a decimal number in ASCII digits")
        return float(text)
    return text


def _not_a_number(key: str, text: str, loc: list[str | int], expected: str) -> InvalidInput:
    msg = f"{text[:40]!r}: expected {expected}"  # the value cut short: it may be megabytes
    return InvalidInput(f"{key} is not a valid number", details=[{"loc": loc, "msg": msg}])


def _coordinates(text: str, loc: list[str | int]) -> list[tuple[float, float, float]]:
    out: list[tuple[float, float, float]] = []
    for k, token in enumerate(text.split()):
        parts = token.split(",")
        if len(parts) not in (2, 3):
            raise InvalidInput(
                "a KML coordinate is lon,lat[,alt]", details=[{"loc": [*loc, k], "msg": repr(token[:40])}]
            )
        if not all(_FLOAT.fullmatch(p) for p in parts):
            raise InvalidInput("a coordinate is not a number", details=[{"loc": [*loc, k], "msg": repr(token[:40])}])
        values = [float(p) for p in parts]
        if not all(math.isfinite(v) for v in values):  # 1e999
            raise InvalidInput("coordinates must be finite", details=[{"loc": [*loc, k], "msg": repr(token[:40])}])
        out.append((values[0], values[1], values[2] if len(values) == 3 else 0.0))
    return out
