"""
OSM import (risouav_planner.osm) on a small PBF written here with pyosmium's writer.

Expected values are by hand: each building's height from its tags, the merge rule's pieces
(areas from footprints projected independently: pyproj geodetic -> ECEF, then the textbook
ECEF -> ENU rotation in numpy), street edges with their speeds and directions; bad inputs.
"""

import json
import math

from geo_oracle import to_enu
import numpy as np
import pytest
from shapely.geometry import Polygon

from risouav_planner import osm
from risouav_planner.errors import RisouavError

LAT0, LON0 = 60.0, 25.0
# bbox of about +-200 m around (LAT0, LON0)
BBOX = (LAT0 - 200 / 111320, LON0 - 200 / 55800, LAT0 + 200 / 111320, LON0 + 200 / 55800)


def ll(x, y):
    """Approximate lon, lat of local metres x (east), y (north): any map of points works."""
    return LON0 + x / (111320 * math.cos(math.radians(LAT0))), LAT0 + y / 111320


def enu_independent(lon, lat):
    """ENU (m) at (LAT0, LON0, 0) by the tests' own ECEF construction."""
    return to_enu(lat, lon, 0.0, (LAT0, LON0, 0.0))


class Osm:
    """Collect nodes, ways and relations, then write them with osmium.SimpleWriter."""

    def __init__(self):
        self.nodes, self.ways, self.rels = {}, [], []
        self.coords = {}

    def node(self, x, y):
        """Return the node id of local point (x, y), one node per point."""
        key = (round(x, 6), round(y, 6))
        if key not in self.coords:
            self.coords[key] = len(self.coords) + 1
            self.nodes[self.coords[key]] = ll(x, y)
        return self.coords[key]

    def rect(self, wid, x0, y0, x1, y1, **tags):
        """Add a closed way around a rectangle; return its corner ids."""
        ids = [self.node(x0, y0), self.node(x1, y0), self.node(x1, y1), self.node(x0, y1)]
        self.ways.append((wid, ids + ids[:1], tags))
        return ids

    def line(self, wid, pts, **tags):
        """Add an open way through local points."""
        self.ways.append((wid, [self.node(x, y) for x, y in pts], tags))

    def write(self, path):
        """Write them as a .osm.pbf file."""
        import osmium
        from osmium.osm.mutable import Node, Relation, Way
        w = osmium.SimpleWriter(str(path))
        for nid in sorted(self.nodes):
            w.add_node(Node(id=nid, location=self.nodes[nid], tags={}))
        for wid, refs, tags in sorted(self.ways):
            w.add_way(Way(id=wid, nodes=refs, tags=tags))
        for rid, members, tags in self.rels:
            w.add_relation(Relation(id=rid, members=members, tags=tags))
        w.close()


RECTS = {   # way id: (x0, y0, x1, y1, tags, expected height, source)
    101: (-150, -150, -130, -130, {'building': 'yes', 'height': '12 m'}, 12.0, 'tagged'),
    102: (-100, -150, -80, -130, {'building': 'house', 'building:levels': '5'}, 15.0,
          'levels'),
    103: (-50, -150, -30, -130, {'building': 'yes'}, 7.0, 'default'),
    104: (0, -150, 20, -130, {'building': 'yes', 'height': '40 ft'}, 12.192, 'tagged'),
    105: (50, -150, 70, -130, {'building': 'yes', 'height': 'abc', 'building:levels': '3'},
          9.0, 'levels'),
    106: (-150, -50, -130, -30, {'building': 'yes', 'height': '10'}, 10.0, 'tagged'),
    107: (-130, -50, -110, -30, {'building': 'yes', 'height': '10'}, 10.0, 'tagged'),
    108: (0, -50, 30, -20, {'building': 'yes', 'height': '30'}, 30.0, 'tagged'),
    109: (20, -40, 50, -10, {'building': 'yes', 'height': '10'}, 10.0, 'tagged'),
    112: (50, 50, 70, 70, {'building': 'no', 'height': '10'}, None, None),
    113: (500, 500, 520, 520, {'building': 'yes', 'height': '5'}, None, None),
}


@pytest.fixture(scope='module')
def city_file(tmp_path_factory):
    """Write a PBF with each height source, merge cases, a multipolygon and streets."""
    o = Osm()
    for wid, (x0, y0, x1, y1, tags, *_rest) in RECTS.items():
        o.rect(wid, x0, y0, x1, y1, **tags)
    # multipolygon relation with a courtyard: outer 50 x 50, inner 20 x 20, height 20
    o.rect(110, -150, 50, -100, 100)
    o.rect(111, -135, 65, -115, 85)
    o.rels.append((201, [('w', 110, 'outer'), ('w', 111, 'inner')],
                   {'type': 'multipolygon', 'building': 'yes', 'height': '20'}))
    # streets along y = 0
    o.line(301, [(-150, 0), (-100, 0), (-50, 0)], highway='residential', maxspeed='30 mph')
    o.line(302, [(-50, 0), (0, 0), (50, 0)], highway='primary', oneway='yes')
    o.line(303, [(50, 0), (100, 0)], highway='secondary', oneway='-1', maxspeed='FI:urban')
    o.line(304, [(-150, 150), (0, 150)], highway='footway')
    o.line(305, [(-150, 170), (0, 170)], highway='service', service='parking_aisle')
    o.line(306, [(300, 0), (400, 0)], highway='residential')   # outside the bbox
    path = tmp_path_factory.mktemp('osm') / 'city.osm.pbf'
    o.write(path)
    return path, o


@pytest.fixture(scope='module')
def city(city_file):
    """Import BBOX with the default height 7 m at the origin (LAT0, LON0, 0)."""
    from risouav_planner.geo import GeoOrigin
    return osm.import_city(city_file[0], BBOX, default_height=7.0,
                           origin=GeoOrigin(LAT0, LON0, 0.0))


def _expected_poly(o, x0, y0, x1, y1):
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    lonlat = np.array([o.nodes[o.coords[(float(x), float(y))]] for x, y in corners])
    return Polygon(enu_independent(lonlat[:, 0], lonlat[:, 1])[:, :2])


def tol(poly):
    """Return the area tolerance of the 1 cm coordinate rounding: perimeter x 1 cm."""
    return poly.length * 0.01


def test_parsers_by_hand():
    assert osm.parse_height('12') == 12.0
    assert osm.parse_height('12 m') == 12.0
    assert osm.parse_height('12.5m') == 12.5
    assert osm.parse_height('12,5 m') == 12.5
    assert osm.parse_height('40 ft') == pytest.approx(12.192)
    assert osm.parse_height('40\'6"') == pytest.approx(40 * 0.3048 + 6 * 0.0254)
    for bad in ('abc', '-5', '0', '3000', '', None, '12 storeys'):
        assert osm.parse_height(bad) is None, bad
    assert osm.parse_levels('5') == 5.0 and osm.parse_levels('2.5') == 2.5
    for bad in ('x', '0', '-1', '500', None):
        assert osm.parse_levels(bad) is None, bad
    assert osm.parse_maxspeed('50') == 50.0
    assert osm.parse_maxspeed('50 km/h') == 50.0
    assert osm.parse_maxspeed('30 mph') == pytest.approx(48.28032)
    assert osm.parse_maxspeed('FI:urban') == 50.0
    assert osm.parse_maxspeed('DE:living_street') == 20.0
    assert osm.parse_maxspeed('walk') == 7.0
    assert osm.parse_maxspeed('50;30') == 50.0
    for bad in ('none', 'signals', '', None, '0'):
        assert osm.parse_maxspeed(bad) is None, bad
    assert osm.oneway({'oneway': 'yes'}) == 1 and osm.oneway({'oneway': '-1'}) == -1
    assert osm.oneway({'junction': 'roundabout'}) == 1
    assert osm.oneway({'highway': 'motorway', 'oneway': 'no'}) == 0
    assert osm.oneway({'highway': 'residential'}) == 0


def test_heights_from_each_source(city):
    assert city.counts['footprints'] == 10     # 9 ways + 1 relation; 'no' and outside left out
    assert city.counts['height_sources'] == {'tagged': 7, 'levels': 2, 'default': 1}
    by_name = {b[2]: b for b in city.buildings}
    for wid in (101, 102, 103, 104, 105):
        _x0, _y0, _x1, _y1, _tags, h, src = RECTS[wid]
        b = by_name[f'osm-w{wid}']
        assert b[1] == pytest.approx(h, abs=1e-9) and b[3] == src, wid
    assert 'osm-w112' not in by_name and 'osm-w113' not in by_name


def test_positions_match_independent_enu(city, city_file):
    _, o = city_file
    by_name = {b[2]: b for b in city.buildings}
    for wid in (101, 104, 105):
        x0, y0, x1, y1 = RECTS[wid][:4]
        want = np.array(_expected_poly(o, x0, y0, x1, y1).exterior.coords)[:-1]
        got = np.array(by_name[f'osm-w{wid}'][0].exterior.coords)[:-1]
        assert len(got) == 4
        # same corners (any start and orientation), to the 1 cm rounding
        d = np.linalg.norm(got[:, None, :] - want[None, :, :], axis=2)
        assert d.min(axis=1).max() < 0.011, (wid, got, want)


def test_merge_rule_tallest_wins(city, city_file):
    _, o = city_file
    by_name = {b[2]: b for b in city.buildings}
    assert len(city.buildings) == 9
    assert city.counts['merged_groups'] == 2 and city.counts['merged_footprints'] == 2
    # equal heights sharing an edge: one footprint, the union
    fg = by_name['osm-w106+1']
    want = _expected_poly(o, *RECTS[106][:4]).union(_expected_poly(o, *RECTS[107][:4]))
    assert fg[1] == 10.0 and fg[0].geom_type == 'Polygon'
    assert fg[0].area == pytest.approx(want.area, abs=tol(want))
    assert fg[0].symmetric_difference(want).area < tol(want)
    # overlapping, different heights: the taller keeps its footprint, the lower loses it
    h = by_name['osm-w108+1']
    i = by_name['osm-w109+1']
    ph, pi = _expected_poly(o, *RECTS[108][:4]), _expected_poly(o, *RECTS[109][:4])
    assert h[1] == 30.0 and i[1] == 10.0
    assert h[0].symmetric_difference(ph).area < tol(ph)
    assert i[0].symmetric_difference(pi.difference(ph)).area < tol(pi)
    assert h[0].intersection(i[0]).area < 0.01
    assert pi.area - i[0].area == pytest.approx(ph.intersection(pi).area, abs=tol(pi))


def test_multipolygon_with_courtyard(city, city_file):
    _, o = city_file
    e = {b[2]: b for b in city.buildings}['osm-r201']
    want = _expected_poly(o, -150, 50, -100, 100).difference(
        _expected_poly(o, -135, 65, -115, 85))
    assert e[1] == 20.0 and len(e[0].interiors) == 1
    assert e[0].area == pytest.approx(want.area, abs=tol(want))     # 2500 - 400 m^2


def test_streets(city, city_file):
    _, o = city_file
    assert city.counts['street_nodes'] == 6 and city.counts['street_edges'] == 5
    ids = {o.coords[(float(x), 0.0)]: x for x in (-150, -100, -50, 0, 50, 100)}
    assert set(city.nodes) == set(ids)
    by_way = {}
    for u, v, length, speed, hw, ow, way in city.edges:
        by_way.setdefault(way, []).append((ids[u], ids[v], length, speed, hw, ow))
        lu, lv = np.array(o.nodes[u]), np.array(o.nodes[v])
        want = enu_independent([lu[0], lv[0]], [lu[1], lv[1]])
        assert length == pytest.approx(float(np.hypot(*(want[1] - want[0])[:2])), abs=1e-3)
        xy = np.array(city.nodes[u])
        assert np.allclose(xy, want[0, :2], atol=1e-3)
    assert sorted(by_way) == [301, 302, 303]
    assert all(e[3] == pytest.approx(48.28032) and not e[5] for e in by_way[301])
    assert [(e[0], e[1]) for e in by_way[302]] == [(-50, 0), (0, 50)]
    assert all(e[3] is None and e[5] for e in by_way[302])
    assert by_way[303] == [(100, 50, pytest.approx(by_way[303][0][2]), 50.0, 'secondary',
                            True)]


def test_bad_inputs(city_file, tmp_path):
    path = city_file[0]
    for text in ('1,2,3', 'a,b,c,d', '60.1,25,60.0,25.1', '91,0,92,1', '1,2,3,4,5', ''):
        with pytest.raises(RisouavError):
            osm.parse_bbox(text)
    with pytest.raises(RisouavError, match='outside the data'):
        osm.import_city(path, (10.0, 10.0, 10.01, 10.01))
    x, y = ll(350, 0)     # on street 306: inside the data, no building
    with pytest.raises(RisouavError, match='no buildings in bbox'):
        osm.import_city(path, (y - 1e-4, x - 2e-4, y + 1e-4, x + 2e-4))
    junk = tmp_path / 'junk.osm.pbf'
    junk.write_bytes(bytes(range(256)) * 20)
    with pytest.raises(RisouavError, match='not a readable OSM PBF'):
        osm.import_city(junk, BBOX)
    empty = tmp_path / 'empty.pbf'
    empty.write_bytes(b'')
    with pytest.raises(RisouavError, match='empty'):
        osm.import_city(empty, BBOX)
    with pytest.raises(RisouavError, match='default-height'):
        osm.import_city(path, BBOX, default_height=-1.0)


def test_geojson_footprints(tmp_path):
    def square(x0, y0, size):
        ring = [ll(x0, y0), ll(x0 + size, y0), ll(x0 + size, y0 + size), ll(x0, y0 + size)]
        return {'type': 'Polygon', 'coordinates': [[list(p) for p in ring + ring[:1]]]}
    doc = {'type': 'FeatureCollection', 'features': [
        {'type': 'Feature', 'properties': {'height': '18 m', 'name': 'a'},
         'geometry': square(-50, -50, 20)},
        {'type': 'Feature', 'properties': {'building:levels': 4, 'name': 'b'},
         'geometry': square(30, 30, 20)}]}
    p = tmp_path / 'b.geojson'
    p.write_text(json.dumps(doc))
    bbox = (LAT0 - 100 / 111320, LON0 - 100 / 55800, LAT0 + 100 / 111320, LON0 + 100 / 55800)
    c = osm.import_city(p, bbox)
    got = {b[2]: (b[1], b[3]) for b in c.buildings}
    assert got == {'a': (18.0, 'tagged'), 'b': (12.0, 'levels')}
    assert c.counts['street_edges'] == 0
    pts, times = osm.free_route(c)
    assert len(pts) == 2 and times[0] > 0


def test_osm_xml_reads_like_pbf(city_file, city, tmp_path):
    from risouav_planner.geo import GeoOrigin
    xml = tmp_path / 'city.osm'
    city_file[1].write(xml)      # osmium picks OSM XML from the name
    assert xml.read_bytes().lstrip().startswith(b'<')
    c = osm.import_city(xml, BBOX, default_height=7.0, origin=GeoOrigin(LAT0, LON0, 0.0))
    assert c.counts == city.counts
    assert sorted((b[2], b[1]) for b in c.buildings) == \
        sorted((b[2], b[1]) for b in city.buildings)
