"""Writes the small bad world-data files of this folder (committed; rerun after editing: python generate.py).

Each file holds one kind of problem; most also hold one or two valid buildings that must still be
imported. tests/test_bad_world_data.py states what each file must give.
"""
import json
import os

D = os.path.dirname(os.path.abspath(__file__))
LON, LAT = -122.55, 45.526
DX, DY = 0.0001283, 0.00009   # ~10 m

def sq(i, j=0, s=1.0):
    x0, y0 = LON + i * 2 * DX, LAT + j * 2 * DY
    return [(x0, y0), (x0 + s * DX, y0), (x0 + s * DX, y0 + s * DY), (x0, y0 + s * DY)]

class Osm:
    def __init__(self): self.nodes, self.body, self.rels, self.nid = [], [], [], 0
    def node(self, lon, lat, nid=None):
        if nid is None:
            self.nid -= 1
            nid = self.nid
        self.nodes.append(f'  <node id="{nid}" lat="{lat:.7f}" lon="{lon:.7f}" visible="true"/>')
        return nid
    def way(self, wid, refs, tags):
        nds = "".join(f'<nd ref="{r}"/>' for r in refs)
        tg = "".join(f'<tag k="{k}" v="{v}"/>' for k, v in tags.items())
        self.body.append(f'  <way id="{wid}" visible="true">{nds}{tg}</way>')
    def square(self, wid, i, j=0, tags=None, s=1.0):
        ids = [self.node(*p) for p in sq(i, j, s)]
        self.way(wid, ids + ids[:1], tags if tags is not None else {"building": "house", "height": "5"})
        return ids
    def rel(self, rid, members, tags):
        m = "".join(f'<member ref="{r}" role="{role}" type="way"/>' for r, role in members)
        tg = "".join(f'<tag k="{k}" v="{v}"/>' for k, v in tags.items())
        self.rels.append(f'  <relation id="{rid}" visible="true">{m}{tg}</relation>')
    def text(self):
        return ('<?xml version="1.0"?>\n<osm version="0.6" upload="false" generator="scmp-sim tests">\n'
                + "\n".join(self.nodes + self.body + self.rels) + "\n</osm>\n")
    def write(self, name):
        open(os.path.join(D, name), "w").write(self.text())

# good reference file (not bad, used to cut the truncated one)
o = Osm()
o.square(-10, 0)
o.square(-11, 1)
o.square(-12, 2)
full = o.text()
open(os.path.join(D, "truncated.osm"), "w").write(full[: len(full) * 2 // 3])
open(os.path.join(D, "empty.osm"), "w").write("")
open(os.path.join(D, "garbage.osm"), "wb").write(bytes((i * 131 + 7) % 256 for i in range(300)))
open(os.path.join(D, "garbage.pbf"), "wb").write(b"\x00\x00\x00\x0d" + bytes((i * 97 + 3) % 256 for i in range(200)))
open(os.path.join(D, "not_osm.osm"), "w").write('<?xml version="1.0"?>\n<kml><Document><name>x</name></Document></kml>\n')
open(os.path.join(D, "json_named.osm"), "w").write('{"type": "FeatureCollection", "features": []}\n')

o = Osm()
o.square(-10, 0)
o.nodes.append('  <node id="-99" lat="nan" lon="-122.55" visible="true"/>')
o.write("nan_coord.osm")

o = Osm()
o.square(-10, 0)
o.square(-11, 1)
ids = [o.node(*p) for p in sq(2)]
o.way(-77, ids, {"building": "house"})          # open: last node != first
o.write("unclosed_ring.osm")

o = Osm()
o.square(-10, 0)
a, b, c, d = [o.node(*p) for p in sq(1)]
o.way(-20, [a, c, b, d, a], {"building": "detached", "height": "4"})   # bow-tie
o.write("self_intersection.osm")

o = Osm()
o.square(-10, 0)
ids = [o.node(*p) for p in sq(1)]
o.way(-30, [ids[0], ids[1], -5000, ids[3], ids[0]], {"building": "yes"})
o.write("missing_nodes.osm")

o = Osm()
o.square(-10, 0)
a, b, c, d = [o.node(*p) for p in sq(1)]
o.way(-40, [a, b, a], {"building": "yes"})                              # 3 nodes
x0, y0 = sq(2)[0]
e, f, g = o.node(x0, y0), o.node(x0 + DX, y0), o.node(x0 + 2 * DX, y0)
o.way(-41, [e, f, g, e], {"building": "yes"})                          # collinear, zero area
o.write("degenerate.osm")

o = Osm()
a, b = o.node(LON, LAT), o.node(LON + 0.001, LAT)
o.way(-1, [a, b], {"highway": "residential", "name": "NE 102nd Ave"})
o.square(-2, 1, tags={"landuse": "grass"})
o.write("no_buildings.osm")

o = Osm()
for k, v in enumerate(["house", "apartments", "yes"]):
    o.square(-(10 + k), k, tags={"building": v})
o.write("missing_heights.osm")

o = Osm()
o.square(-10, 0)
ids = [o.node(*p) for p in sq(1)]
o.nodes.append('  <node id="-900" lat="95.0" lon="-122.55" visible="true"/>')
o.nodes.append('  <node id="-901" lat="45.5" lon="190.0" visible="true"/>')
o.way(-50, [ids[0], -900, -901, ids[0]], {"building": "yes"})
o.write("huge_coords.osm")

o = Osm()
o.square(-10, 0)
o.rel(-60, [(-61, "outer"), (-62, "inner")], {"type": "multipolygon", "building": "yes"})  # members absent
ids = [o.node(*p) for p in sq(3, 0, 2.0)]
o.way(-71, ids[:3], {})                                                  # open outer, nothing to join
o.rel(-70, [(-71, "outer")], {"type": "multipolygon", "building": "yes"})
o.write("bad_relations.osm")

o = Osm()
o.square(-10, 0, tags={"building": "house", "height": "tall", "building:levels": "2"})
o.square(-11, 1, tags={"building": "house", "height": "-3", "building:levels": "many"})
o.square(-12, 2, tags={"building": "house", "height": "12 furlongs"})
o.write("garbage_heights.osm")

o = Osm()
ids = [o.node(*p) for p in sq(0)]
o.way(-1, ids, {"building": "yes"})
o.way(-2, [ids[0], -777, ids[2], ids[0]], {"building": "yes"})
o.write("all_bad.osm")

# ---- GeoJSON
def ring(i, j=0, s=1.0):
    r = [list(p) for p in sq(i, j, s)]
    return r + [r[0]]
def feat(fid, geom, props=None):
    return {"type": "Feature", "id": fid, "properties": props if props is not None else {"building": "house", "height": 5},
            "geometry": geom}
def poly(i, j=0):
    return {"type": "Polygon", "coordinates": [ring(i, j)]}
def fc(features, **kw):
    return {"type": "FeatureCollection", **kw, "features": features}
def wj(name, obj, raw=False):
    with open(os.path.join(D, name), "w") as fh:
        fh.write(obj if raw else json.dumps(obj, indent=1) + "\n")

wj("empty.geojson", "", raw=True)
wj("not_json.geojson", "this is not JSON { [\n", raw=True)
good = json.dumps(fc([feat(1, poly(0)), feat(2, poly(1))]), indent=1)
wj("truncated.geojson", good[: len(good) // 2], raw=True)
wj("array.geojson", [feat(1, poly(0))])
wj("single_feature.geojson", feat(1, poly(0)))
wj("features_not_list.geojson", {"type": "FeatureCollection", "features": {"a": feat(1, poly(0))}})
wj("projected_crs.geojson", fc([{"type": "Feature", "id": 1, "properties": {},
                                 "geometry": {"type": "Polygon", "coordinates": [[[7654321.0, 690000.0], [7654331.0, 690000.0], [7654331.0, 690010.0], [7654321.0, 690000.0]]]}}],
                               crs={"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::2913"}}))
wj("wrong_types.geojson", fc([
    feat(1, poly(0)),
    "a string, not a feature",
    feat(3, poly(2), props=["building", "house"]),
    feat(4, "Polygon"),
    feat(5, {"type": "Polygon", "coordinates": [[["-122.55", "45.52"], ["-122.54", "45.52"], ["-122.54", "45.53"], ["-122.55", "45.52"]]]}),
    feat(6, {"type": "Polygon", "coordinates": "[[0, 0]]"}),
    {"type": "Feature", "id": 7, "properties": {"building": "house", "height": [1, 2]}, "geometry": poly(4)},
]))
wj("non_polygon.geojson", fc([
    feat("a", poly(0)),
    feat("pt", {"type": "Point", "coordinates": [LON, LAT]}),
    feat("line", {"type": "LineString", "coordinates": ring(1)}),
    feat("gc", {"type": "GeometryCollection", "geometries": [poly(2)]}),
]))
wj("missing_geometry.geojson", fc([
    feat(1, poly(0)),
    {"type": "Feature", "id": 2, "properties": {"building": "house"}},
    feat(3, None),
]))
wj("nan_coords.geojson", good.replace(str(ring(1)[2][0]), "NaN", 1).replace('"id": 2', '"id": "nan-one"'), raw=True)
wj("huge_coords.geojson", fc([
    feat(1, poly(0)),
    feat(2, {"type": "Polygon", "coordinates": [[[1e10, 45.0], [1e10 + 1, 45.0], [1e10 + 1, 45.1], [1e10, 45.0]]]}),
    feat(3, {"type": "Polygon", "coordinates": [[[-122.5, 1e300], [-122.4, 1e300], [-122.4, 45.1], [-122.5, 1e300]]]}),
]))
wj("unclosed.geojson", fc([
    feat(1, poly(0)),
    feat(2, {"type": "Polygon", "coordinates": [ring(1)[:-1]]}),
    feat(3, {"type": "Polygon", "coordinates": [ring(2)[:3]]}),
]))
wj("self_intersection.geojson", fc([
    feat(1, poly(0)),
    feat("bowtie", {"type": "Polygon", "coordinates": [[ring(1)[0], ring(1)[2], ring(1)[1], ring(1)[3], ring(1)[0]]]}),
]))
wj("missing_heights.geojson", fc([
    feat(1, poly(0), {"BLDG_TYPE": "house"}),
    feat(2, poly(1), {"BLDG_TYPE": "apartments", "AVG_HEIGHT": None, "NUM_STORY": None}),
    feat(3, poly(2), {"BLDG_TYPE": "retail", "AVG_HEIGHT": "", "NUM_STORY": 0}),
]))
wj("empty_collection.geojson", fc([]))

