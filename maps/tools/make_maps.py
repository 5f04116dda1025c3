"""
Generate the shipped city maps (buildings.geojson) from a seeded street-grid layout.

Run from the repository root: ``python maps/tools/make_maps.py``. The output is committed, so
the scenarios do not depend on this script at load time; it documents how they were made.
Coordinates are integers in metres (local ENU), so that walls, corners and the analytic LoS
tests are exact in floating point.
"""

import json
import pathlib

import numpy as np

HERE = pathlib.Path(__file__).resolve().parents[1]


def _feature(ring, height, name):
    ring = [list(map(float, p)) for p in ring]
    ring.append(ring[0])
    return {'type': 'Feature', 'properties': {'height': float(height), 'name': name},
            'geometry': {'type': 'Polygon', 'coordinates': [ring]}}


def _box(x0, y0, x1, y1):
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def dense_urban():
    """
    Dense block city of the paper's Section IV (Fig. 5), redrawn on a 70 m street grid.

    Streets 20 m wide on the lines x, y = 70 i; blocks 50 m x 50 m; each block holds two to
    four buildings 20-90 m tall (taller away from the base station block) separated by 4 m
    alleys; two blocks hold an L-shaped (non-convex) building. The base-station block at
    (-35, -35) has one 45 m building carrying the mast.
    """
    rng = np.random.default_rng(2023)
    feats = []
    for i in range(-2, 5):
        for j in range(-2, 3):
            x0, y0 = 70 * i + 10, 70 * j + 10
            x1, y1 = x0 + 50, y0 + 50
            far = np.hypot(x0 + 25 + 35, y0 + 25 + 35) / 300.0
            lo_h, hi_h = 20.0 + 15.0 * min(far, 1.0), 55.0 + 35.0 * min(far, 1.0)
            tag = f'b{i}_{j}'
            if (i, j) == (-1, -1):
                feats.append(_feature(_box(x0, y0, x1, y1), 45, tag + '_bs'))
                continue
            if (i, j) in ((1, 1), (3, -1)):
                ring = [(x0, y0), (x1, y0), (x1, y0 + 20), (x0 + 20, y0 + 20), (x0 + 20, y1),
                        (x0, y1)]
                feats.append(_feature(ring, round(rng.uniform(lo_h, hi_h)), tag + '_L'))
                feats.append(_feature(_box(x0 + 26, y0 + 26, x1, y1),
                                      round(rng.uniform(lo_h, hi_h)), tag + '_c'))
                continue
            kind = rng.integers(0, 3)
            if kind == 0:      # two slabs split along x
                parts = [_box(x0, y0, x0 + 23, y1), _box(x0 + 27, y0, x1, y1)]
            elif kind == 1:    # two slabs split along y
                parts = [_box(x0, y0, x1, y0 + 23), _box(x0, y0 + 27, x1, y1)]
            else:              # four towers
                parts = [_box(x0, y0, x0 + 23, y0 + 23), _box(x0 + 27, y0, x1, y0 + 23),
                         _box(x0, y0 + 27, x0 + 23, y1), _box(x0 + 27, y0 + 27, x1, y1)]
            for n, ring in enumerate(parts):
                feats.append(_feature(ring, round(rng.uniform(lo_h, hi_h)), f'{tag}_{n}'))
    return {'type': 'FeatureCollection', 'features': feats}


def twin_towers():
    """
    Second layout: an office district on a 90 m x 60 m grid with 30 m wide streets.

    Street centre lines at x = 90 i and y = 60 j; 60 m x 30 m blocks with two buildings of
    15-70 m each, two 95 m towers, and a park block holding a rotated convex tower shipped as
    a mesh (tower.stl, the mesh path); two base stations (see scenario.yaml).
    """
    rng = np.random.default_rng(77)
    feats = []
    for i in range(-1, 5):
        for j in range(-1, 3):
            x0, y0 = 90 * i + 15, 60 * j + 15
            x1, y1 = x0 + 60, y0 + 30
            if (i, j) in ((1, 0), (3, 1)):
                feats.append(_feature(_box(x0 + 10, y0, x1 - 10, y1), 95, f't{i}_{j}'))
                continue
            if (i, j) == (2, 0):
                continue       # park block: holds the mesh tower
            feats.append(_feature(_box(x0, y0, x0 + 28, y1), round(rng.uniform(15, 70)),
                                  f'w{i}_{j}'))
            feats.append(_feature(_box(x0 + 32, y0, x1, y1), round(rng.uniform(15, 70)),
                                  f'e{i}_{j}'))
    return {'type': 'FeatureCollection', 'features': feats}


def tower_mesh(path):
    """Write a 20 m x 12 m x 60 m tower rotated 30 degrees about z in the park block (STL)."""
    import trimesh
    box = trimesh.creation.box(extents=(20.0, 12.0, 60.0))
    box.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 6, [0, 0, 1]))
    box.apply_translation([225.0, 30.0, 30.0])
    box.export(str(path))


def main():
    """Write every shipped map."""
    (HERE / 'dense_urban' / 'buildings.geojson').write_text(json.dumps(dense_urban()) + '\n')
    (HERE / 'twin_towers' / 'buildings.geojson').write_text(json.dumps(twin_towers()) + '\n')
    tower_mesh(HERE / 'twin_towers' / 'tower.stl')


if __name__ == '__main__':
    main()
