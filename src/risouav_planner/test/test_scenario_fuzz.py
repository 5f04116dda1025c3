"""
Fuzz of the scenario loader and of route files: a RisouavError, never another exception.

Every mutated file ends in a scenario (then a Stage 1 plan or a RisouavError) or a RisouavError.

The mutations are drawn from one seeded generator (the same 600 cases on every run): dropped
sections and keys, wrong types, NaN/inf, huge and negative numbers, truncated files, non-UTF-8
bytes and broken GeoJSON.
"""

import copy
import json
import shutil

import numpy as np
import pytest
import yaml

from risouav_planner.errors import RisouavError
from risouav_planner.route import load_route_file
from risouav_planner.scenario import load_scenario
from risouav_planner.stage1 import plan_tube
from risouav_planner.testing import repo_root

BASE = repo_root() / 'maps' / 'dense_urban'
BAD_VALUES = [None, 'text', True, [], {}, [1, 2], float('nan'), float('inf'), -float('inf'),
              -1, 0, 1e300, -1e300, 10 ** 15, 0.5, '', [[0, 0]], {'a': 1}]


def _paths(doc, prefix=()):
    """Every key path of a nested mapping/list document."""
    out = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.append(prefix + (k,))
            out += _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out.append(prefix + (i,))
            out += _paths(v, prefix + (i,))
    return out


def _set(doc, path, value, drop=False):
    node = doc
    for k in path[:-1]:
        node = node[k]
    if drop:
        del node[path[-1]]
    else:
        node[path[-1]] = value


def _mutate_doc(doc, rng):
    doc = copy.deepcopy(doc)
    for _ in range(int(rng.integers(1, 4))):
        paths = _paths(doc)
        if not paths:
            break
        path = paths[int(rng.integers(len(paths)))]
        kind = rng.random()
        if kind < 0.3:
            _set(doc, path, None, drop=True)
        elif kind < 0.9:
            _set(doc, path, copy.deepcopy(BAD_VALUES[int(rng.integers(len(BAD_VALUES)))]))
        else:
            _set(doc, path, 'unknown')
            if isinstance(path[-1], str):
                parent = doc
                for k in path[:-1]:
                    parent = parent[k]
                if isinstance(parent, dict):
                    parent['not_a_key'] = 1
    return doc


def _mutate_bytes(data, rng):
    kind = rng.random()
    if kind < 0.4:
        return data[:int(rng.integers(0, len(data)))]
    if kind < 0.8:
        i = int(rng.integers(0, len(data)))
        return data[:i] + bytes([int(rng.integers(0x80, 0x100))]) + data[i:]
    i = int(rng.integers(0, len(data)))
    return data[:i] + bytes(rng.integers(0, 256, int(rng.integers(1, 9))).tolist()) + data[i:]


def _check_case(tmp, plan_if_loaded):
    try:
        scenario = load_scenario(tmp)
    except RisouavError as exc:
        assert str(exc) and '\n' not in str(exc).strip(), repr(str(exc))
        return 'refused'
    if plan_if_loaded:
        try:
            plan_tube(scenario, rng=np.random.default_rng(0))
        except RisouavError:
            return 'loaded, plan refused'
        return 'planned'
    return 'loaded'


@pytest.fixture
def case_dir(tmp_path):
    d = tmp_path / 'scenario'
    shutil.copytree(BASE, d)
    return d


def test_scenario_loader_fuzz(case_dir):
    """600 mutations of dense_urban: yaml structure, yaml bytes, GeoJSON structure and bytes."""
    rng = np.random.default_rng(20261215)
    doc = yaml.safe_load((BASE / 'scenario.yaml').read_text())
    geo = json.loads((BASE / 'buildings.geojson').read_text())
    yml_bytes = (BASE / 'scenario.yaml').read_bytes()
    geo_bytes = (BASE / 'buildings.geojson').read_bytes()
    outcomes = {}
    for i in range(600):
        (case_dir / 'scenario.yaml').write_bytes(yml_bytes)
        (case_dir / 'buildings.geojson').write_bytes(geo_bytes)
        family = i % 4
        if family == 0:
            (case_dir / 'scenario.yaml').write_text(yaml.safe_dump(_mutate_doc(doc, rng)))
        elif family == 1:
            (case_dir / 'scenario.yaml').write_bytes(_mutate_bytes(yml_bytes, rng))
        elif family == 2:
            g = _mutate_doc({'g': geo['features'][:int(rng.integers(0, 6))]} if
                            rng.random() < 0.2 else geo, rng)
            (case_dir / 'buildings.geojson').write_text(json.dumps(g))
        else:
            (case_dir / 'buildings.geojson').write_bytes(_mutate_bytes(geo_bytes, rng))
        try:
            out = _check_case(case_dir, plan_if_loaded=(i % 10 == 0))
        except RisouavError:
            raise
        except Exception as exc:  # the failure this test exists to find
            raise AssertionError(f'case {i} (family {family}) raised {type(exc).__name__}: '
                                 f'{exc}') from exc
        outcomes[out] = outcomes.get(out, 0) + 1
    assert outcomes.get('refused', 0) >= 300, outcomes   # the mutations do break the file
    assert sum(v for k, v in outcomes.items() if k != 'refused') >= 10, outcomes


def test_route_file_fuzz(tmp_path):
    """200 mutations of a route file (the route listener's and the ambulance's input)."""
    rng = np.random.default_rng(7)
    good = {'route_id': 'r1', 'route_points': [[0, 0], [70, 0], [70, 70]],
            'segment_times': [8.0, 8.3]}
    good_bytes = yaml.safe_dump(good).encode()
    path = tmp_path / 'route.yaml'
    refused = 0
    for i in range(200):
        if i % 2:
            path.write_bytes(_mutate_bytes(good_bytes, rng))
        else:
            path.write_text(yaml.safe_dump(_mutate_doc(good, rng)))
        try:
            route = load_route_file(path)
        except RisouavError as exc:
            assert str(path) in str(exc)
            refused += 1
            continue
        except Exception as exc:
            raise AssertionError(f'case {i} raised {type(exc).__name__}: {exc}') from exc
        assert np.isfinite(route.route_points).all() and (route.segment_times > 0).all()
    assert refused >= 100


@pytest.mark.parametrize('edit, key', [
    (lambda d: d.pop('planner'), 'planner'),
    (lambda d: d.pop('limits'), 'limits'),
    (lambda d: d.pop('map'), 'map'),
    (lambda d: d['limits'].update(z_min=-5.0), 'limits.z_min'),
    (lambda d: d['limits'].update(z_min=140.0), 'limits.z_min'),
    (lambda d: d['uav'].update(start=[1000.0, 0.0, 60.0]), 'uav.start'),
    (lambda d: d['uav'].update(start=[0.0, -8.0, 500.0]), 'uav.start'),
    (lambda d: d['base_stations'][0].update(position=[-900.0, 0.0, 60.0]),
     'base_stations[0].position'),
    (lambda d: d['channel'].update(num_elements=10 ** 15), 'channel.num_elements'),
    (lambda d: d['planner'].update(samples_per_point=10 ** 9), 'planner.samples_per_point'),
])
def test_impossible_values_are_named(case_dir, edit, key):
    doc = yaml.safe_load((case_dir / 'scenario.yaml').read_text())
    edit(doc)
    (case_dir / 'scenario.yaml').write_text(yaml.safe_dump(doc))
    with pytest.raises(RisouavError) as err:
        load_scenario(case_dir)
    assert f'scenario.yaml: {key}' in str(err.value), str(err.value)


def test_non_utf8_and_absurd_building_height(case_dir):
    yml = case_dir / 'scenario.yaml'
    yml.write_bytes(yml.read_bytes().replace(b'dense_urban', b'dense\xff_urban', 1))
    with pytest.raises(RisouavError, match='UTF-8'):
        load_scenario(case_dir)
    shutil.copy(BASE / 'scenario.yaml', yml)
    geo = json.loads((case_dir / 'buildings.geojson').read_text())
    geo['features'][3]['properties']['height'] = 1e300
    (case_dir / 'buildings.geojson').write_text(json.dumps(geo))
    with pytest.raises(RisouavError, match=r'features\[3\].*height'):
        load_scenario(case_dir)
