"""
MCAP schemas and QoS metadata exactly as rosbag2 writes them on Jazzy (no rclpy import).

The schema of a channel is the `ros2msg` text of its type: the top-level `.msg` file, then for
every dependency (recursively, depth first, each once) a line of 80 `=`, a line `MSG: pkg/Type`
and that type's `.msg` text. Dependencies are found with the field-type regex rosbag2's
LocalMessageDefinitionSource uses, in its (sorted) order, so that the bytes match rosbag2's.
When no `.msg` exists the `.idl` is used (`ros2idl`), as rosbag2 falls back.

QoS profiles are plain dicts with the string policies Jazzy writes (`reliable`,
`transient_local`, `keep_last`, ...) and durations as {sec, nsec}; `qos_profiles_to_yaml`
renders the `offered_qos_profiles` channel metadata the way yaml-cpp's Dump does.
"""

import importlib
import os
import re

from risouav_planner.errors import RisouavError
import yaml

SEPARATOR = '=' * 80
MSG_FIELD_TYPE_RE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
IDL_INCLUDE_RE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string'))
_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_RE = re.compile(rf'^({_NAME})/(?:({_NAME})/)?({_NAME})$')

# RMW_DURATION_INFINITE as rclcpp reports it: {sec: INT64_MAX // 1e9, nsec: remainder}.
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}
QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')
_DURATION_KEYS = ('deadline', 'lifespan', 'liveliness_lease_duration')


def share_prefixes(prefix_path=None):
    """Install prefixes searched for share/<pkg>/msg, from AMENT_PREFIX_PATH by default."""
    text = os.environ.get('AMENT_PREFIX_PATH', '') if prefix_path is None else prefix_path
    if isinstance(text, str):
        return [p for p in text.split(os.pathsep) if p]
    return list(text)


def split_type(type_name):
    """'pkg/msg/Type' or 'pkg/Type' -> (pkg, interface namespace, Type)."""
    match = _TYPE_RE.match(type_name)
    if not match:
        raise RisouavError(f'type name {type_name!r} is not pkg/Type or pkg/msg/Type',
                           'mcap_schema')
    return match.group(1), match.group(2) or 'msg', match.group(3)


def msg_dependencies(text, package):
    """Sorted set of dependency types 'pkg/Type' of a .msg text (rosbag2's regex)."""
    deps = set()
    for match in MSG_FIELD_TYPE_RE.finditer(text):
        name = match.group(1)
        if name in PRIMITIVE_TYPES:
            continue
        deps.add(name if '/' in name else f'{package}/{name}')
    return sorted(deps)


def idl_dependencies(text):
    """Sorted set of included IDL types 'pkg/msg/Type' of an .idl text."""
    return sorted(set(IDL_INCLUDE_RE.findall(text)))


class SchemaNotFound(RisouavError):
    """No .msg/.idl file for a type under any prefix."""


def _find_file(type_name, ext, prefixes):
    package, namespace, name = split_type(type_name)
    for prefix in prefixes:
        path = os.path.join(prefix, 'share', package, namespace, name + ext)
        if os.path.isfile(path):
            return path, package
    raise SchemaNotFound(f'no {namespace}/{name}{ext} of package {package} under '
                         f'{os.pathsep.join(prefixes) or "(empty AMENT_PREFIX_PATH)"}',
                         type_name)


def import_type(type_name):
    """Return the installed Python message class of a 'pkg/msg/Name' type."""
    package, namespace, name = split_type(type_name)
    return getattr(importlib.import_module(f'{package}.{namespace}'), name)


def message_definition(type_name, prefix_path=None):
    """
    Full schema text of a type as rosbag2 builds it: returns (encoding, text).

    encoding is 'ros2msg' (from .msg files) or 'ros2idl' (fallback to .idl); raises
    SchemaNotFound when neither exists.
    """
    prefixes = share_prefixes(prefix_path)
    cache = {}

    def load(dep, ext):
        if (dep, ext) not in cache:
            path, package = _find_file(dep, ext, prefixes)
            with open(path, encoding='utf-8') as f:
                text = f.read()
            deps = msg_dependencies(text, package) if ext == '.msg' else idl_dependencies(text)
            cache[(dep, ext)] = (text, deps)
        return cache[(dep, ext)]

    def append_recursive(name, ext, seen, depth):
        if depth <= 0:
            raise RisouavError('maximum recursion depth resolving the definition', type_name)
        text, deps = load(name, ext)
        out = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                out.append('\n' + delimiter(dep, ext) + append_recursive(dep, ext, seen,
                                                                         depth - 1))
        return ''.join(out)

    try:
        return 'ros2msg', append_recursive(type_name, '.msg', set(), 50)
    except SchemaNotFound:
        pass
    return 'ros2idl', delimiter(type_name, '.idl') + append_recursive(type_name, '.idl', set(), 50)


def delimiter(type_name, ext='.msg'):
    """Return the separator block before a dependency's text: 80 '=' then 'MSG: pkg/Type'."""
    kind = 'MSG' if ext == '.msg' else 'IDL'
    return f'{SEPARATOR}\n{kind}: {type_name}\n'


def default_qos(**overrides):
    """Make a QoS dict with rclcpp's defaults (keep_last 10, reliable, volatile), overridden."""
    qos = {'history': 'keep_last', 'depth': 10, 'reliability': 'reliable',
           'durability': 'volatile', 'deadline': dict(INFINITE_DURATION),
           'lifespan': dict(INFINITE_DURATION), 'liveliness': 'automatic',
           'liveliness_lease_duration': dict(INFINITE_DURATION),
           'avoid_ros_namespace_conventions': False}
    qos.update(overrides)
    return qos


def qos_profiles_to_yaml(profiles):
    """
    Render the `offered_qos_profiles` channel metadata as rosbag2 (yaml-cpp Dump) does.

    profiles: list of QoS dicts (see default_qos). An empty list gives ''.
    """
    lines = []
    for qos in profiles:
        first = True
        for key in QOS_KEYS:
            value = qos[key]
            lead = '- ' if first else '  '
            first = False
            if key in _DURATION_KEYS:
                lines.append(f'{lead}{key}:')
                lines.append(f'    sec: {int(value["sec"])}')
                lines.append(f'    nsec: {int(value["nsec"])}')
            elif isinstance(value, bool):
                lines.append(f'{lead}{key}: {"true" if value else "false"}')
            else:
                lines.append(f'{lead}{key}: {value}')
    return '\n'.join(lines)


_HISTORY = {1: 'keep_last', 2: 'keep_all', 0: 'system_default'}
_RELIABILITY = {1: 'reliable', 2: 'best_effort', 0: 'system_default', 4: 'best_available'}
_DURABILITY = {1: 'transient_local', 2: 'volatile', 0: 'system_default', 4: 'best_available'}
_LIVELINESS = {1: 'automatic', 3: 'manual_by_topic', 0: 'system_default', 4: 'best_available'}


def qos_profiles_from_yaml(text):
    """
    Parse `offered_qos_profiles` (Jazzy strings or the integers older distributions wrote).

    Returns a list of QoS dicts; '' gives []. Raises RisouavError on malformed text.
    """
    if not text or not text.strip():
        return []
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RisouavError(f'offered_qos_profiles is not YAML: {exc}', 'channel metadata')
    if not isinstance(items, list):
        raise RisouavError('offered_qos_profiles is not a list', 'channel metadata')
    out = []
    for item in items:
        if not isinstance(item, dict):
            raise RisouavError('offered_qos_profiles entry is not a mapping',
                               'channel metadata')
        qos = default_qos()
        for key, table in (('history', _HISTORY), ('reliability', _RELIABILITY),
                           ('durability', _DURABILITY), ('liveliness', _LIVELINESS)):
            if key in item:
                value = item[key]
                qos[key] = table.get(value, 'unknown') if isinstance(value, int) else str(value)
        for key in _DURATION_KEYS:
            if isinstance(item.get(key), dict):
                qos[key] = {'sec': int(item[key].get('sec', 0)),
                            'nsec': int(item[key].get('nsec', 0))}
        if 'depth' in item:
            qos['depth'] = int(item['depth'])
        if 'avoid_ros_namespace_conventions' in item:
            qos['avoid_ros_namespace_conventions'] = bool(item['avoid_ros_namespace_conventions'])
        out.append(qos)
    return out
