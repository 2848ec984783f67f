"""``DIR/map.osm``: the OSM the edge map-matches against (OSM XML).

For an OSM source, every ``highway`` way with a node near the road (the road itself, the opposite
carriageway, ramps) is cut from the source file, complete with its nodes and tags.  For OpenDRIVE
and Lanelet2 sources one way per road piece is synthesised along the carriageway centre (negative
ids, ``highway=motorway``, ``lanes``, ``oneway=yes``), like a mapper's sparse polyline.
Metadata (versions, users, timestamps) is left out so the file is reproducible.
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from edge_agent.errors import SourceError
from edge_agent.output import write_atomic
from edge_agent.sim.road import Road

OsmWayRow = tuple[int, list[int], dict[str, str]]
MARGIN_M = 150.0
SYNTH_NODE_SPACING_M = 40.0


def road_bbox(road: Road, margin_m: float = MARGIN_M) -> tuple[float, float, float, float]:
    """lon/lat box around every boundary of the road, ``margin_m`` wider."""
    pts = []
    for p in range(road.n_positions):
        xy = road.boundary_xy(p)
        pts.append(xy[~np.isnan(xy[:, 0])])
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0) - margin_m, allp.max(axis=0) + margin_m
    corners = road.frame.to_geodetic([lo[0], hi[0]], [lo[1], hi[1]], [0.0, 0.0])
    return float(corners[0, 0]), float(corners[0, 1]), float(corners[1, 0]), float(corners[1, 1])


def cut_osm(
    source: Path, bbox: tuple[float, float, float, float]
) -> tuple[dict[int, tuple[float, float]], list[OsmWayRow]]:
    """Nodes and ways of every highway way with at least one node inside bbox."""
    import osmium

    minlon, minlat, maxlon, maxlat = bbox
    nodes: dict[int, tuple[float, float]] = {}
    ways: list[OsmWayRow] = []

    class _Cut(osmium.SimpleHandler):
        def way(self, w: osmium.osm.Way) -> None:
            if "highway" not in w.tags:
                return
            try:
                locs = [(n.ref, n.lon, n.lat) for n in w.nodes]
            except osmium.InvalidLocationError:
                return
            if any(minlon <= lon <= maxlon and minlat <= lat <= maxlat for _, lon, lat in locs):
                ways.append((w.id, [r for r, _, _ in locs], dict(w.tags)))
                for ref, lon, lat in locs:
                    nodes[ref] = (lon, lat)

    try:
        _Cut().apply_file(str(source), locations=True)
    except RuntimeError as exc:
        raise SourceError(f"cannot read OSM file {source}: {exc}") from exc
    return nodes, ways


def synthesise_osm(road: Road) -> tuple[dict[int, tuple[float, float]], list[OsmWayRow]]:
    """One way per piece along the carriageway centre, sharing the junction nodes."""
    nodes: dict[int, tuple[float, float]] = {}
    ways: list[OsmWayRow] = []
    next_id = -1000
    junction: int | None = None
    for k, piece in enumerate(road.pieces):
        r0, r1 = road.piece_rows(k)
        rows = np.arange(r0, r1 + 1)
        centre = 0.5 * (road.piece_offsets[k][:, 0] + road.piece_offsets[k][:, -1])
        step = max(1, round(SYNTH_NODE_SPACING_M / road.ref.ds))
        pick = np.unique(np.concatenate([np.arange(0, len(rows), step), [len(rows) - 1]]))
        xy = road.ref.xy[rows[pick]] + road.ref.normal[rows[pick]] * centre[pick, None]
        lla = road.frame.to_geodetic(xy[:, 0], xy[:, 1], np.zeros(len(xy)))
        refs = []
        for j, (lon, lat, _) in enumerate(lla.tolist()):
            if j == 0 and junction is not None:
                refs.append(junction)
                continue
            nodes[next_id] = (lon, lat)
            refs.append(next_id)
            next_id -= 1
        junction = refs[-1]
        tags = {"highway": "motorway", "lanes": str(piece.lane_count), "oneway": "yes", "source": road.source}
        ways.append((piece.way_id, refs, tags))
    return nodes, ways


def _coord(value: float) -> str:
    # OSM's fixed point, as libosmium prints it: 7 decimals, trailing zeros dropped.
    q = round(value * 10_000_000)
    sign, q = ("-" if q < 0 else ""), abs(q)
    return f"{sign}{q // 10_000_000}.{q % 10_000_000:07d}".rstrip("0").rstrip(".")


def _attr(text: str) -> str:
    return quoteattr(text, {"\n": "&#10;", "\r": "&#13;", "\t": "&#9;"})


def osm_xml(nodes: dict[int, tuple[float, float]], ways: list[OsmWayRow]) -> bytes:
    """The OSM XML document of these nodes and ways, sorted by id (so the bytes are reproducible)."""
    lines = ["<?xml version='1.0' encoding='UTF-8'?>", '<osm version="0.6" generator="edge-agent simulate">']
    for node_id in sorted(nodes):
        lon, lat = nodes[node_id]
        lines.append(f'  <node id="{node_id}" lat="{_coord(lat)}" lon="{_coord(lon)}"/>')
    for way_id, refs, tags in sorted(ways, key=lambda w: w[0]):
        lines.append(f'  <way id="{way_id}">')
        lines.extend(f'    <nd ref="{ref}"/>' for ref in refs)
        lines.extend(f"    <tag k={_attr(k)} v={_attr(v)}/>" for k, v in sorted(tags.items()))
        lines.append("  </way>")
    lines.append("</osm>")
    return ("\n".join(lines) + "\n").encode("utf-8")


def write_osm(path: Path, nodes: dict[int, tuple[float, float]], ways: list[OsmWayRow]) -> None:
    # Not pyosmium's SimpleWriter: one that fails mid-stream (a full disk) aborts the whole process
    # when it is destroyed (libosmium throws from its destructor), and it writes under the final
    # name.  The document is small (the OSM around one road), so it is built in memory instead.
    write_atomic(path, osm_xml(nodes, ways))


def write_map_osm(path: Path, road: Road, source: Path | None) -> int:
    """Write map.osm; returns the number of ways written."""
    if source is not None:
        nodes, ways = cut_osm(source, road_bbox(road))
    else:
        nodes, ways = synthesise_osm(road)
    write_osm(path, nodes, ways)
    return len(ways)
