"""
Look inside a running ROS 2 graph: ros2cli's topic, node, param and service verbs on rclpy.

ros2cli (and rosidl_runtime_py) are not installable here, so this module provides what
`risouav topic|node|param|service` need, in ros2cli Jazzy's output formats:

- message <-> dict/YAML conversion (rosidl_runtime_py's message_to_yaml and
  set_message_fields, same shapes), interface lookup from a type string;
- parameter values <-> Python (ros2param's YAML parsing of a value, its get/dump formats);
- `Graph`: a hidden rclpy node in its own context that waits `spin_time` for discovery, and
  the graph queries and calls of each command.

Errors the user should see (unknown topic/node/service, bad type) raise IntrospectError;
`run_command` prints them on stderr and returns exit code 1.
"""

import array
import importlib
import math
import os
import sys
import time

import yaml

# rmw's node name of an endpoint whose node is not known (yet)
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'


SPIN_HELP = ('seconds to wait for discovery (default {}); a command about one name stops '
             'waiting as soon as that name is seen')


def add_spin_time(parser, default=5.0):
    """Add ros2cli's --spin-time S (discovery wait) to a sub-command's parser."""
    parser.add_argument('--spin-time', type=float, default=default, metavar='S',
                        help=SPIN_HELP.format(default))


class IntrospectError(Exception):
    """A user-facing error of an introspection command (printed without traceback)."""


# ---------------------------------------------------------------------------------------------
# Interfaces and message <-> dict (pure Python over the generated message classes)

def get_interface(type_str, kind='msg'):
    """Return the class of 'pkg/msg/Name' (or 'pkg/Name'); kind is 'msg' or 'srv'."""
    parts = type_str.strip().split('/')
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or not all(parts) or parts[1] != kind:
        raise IntrospectError(f"The passed {'message' if kind == 'msg' else 'service'} type "
                              f"is invalid: '{type_str}' (expected pkg/{kind}/Name)")
    try:
        module = importlib.import_module(f'{parts[0]}.{kind}')
        return getattr(module, parts[2])
    except (ImportError, AttributeError):
        raise IntrospectError(f"The {'message' if kind == 'msg' else 'service'} type "
                              f"'{type_str}' is invalid (not installed)") from None


def is_message(value):
    """Tell whether value is a generated ROS message instance."""
    return hasattr(type(value), 'get_fields_and_field_types') and hasattr(value, '__slots__')


def _element_type(field_type):
    """Split a field type string into (element type, 'seq'|'array'|None)."""
    if field_type.startswith('sequence<'):
        return field_type[len('sequence<'):-1].split(',')[0].strip(), 'seq'
    if field_type.endswith(']'):
        return field_type[:field_type.rindex('[')], 'array'
    return field_type, None


def _abbreviate(field_type, value):
    # rosidl_runtime_py's --no-arr placeholders
    element, kind = _element_type(field_type)
    if kind == 'array':
        return f'<array type: {field_type}>'
    return f'<sequence type: {element}, length: {len(value)}>'


def _to_plain(value, field_type='', no_arr=False):
    if is_message(value):
        return message_to_dict(value, no_arr=no_arr)
    if isinstance(value, (list, tuple, array.array)) or hasattr(value, 'tolist'):
        if no_arr and _element_type(field_type)[1] is not None:
            return _abbreviate(field_type, value)
        items = value.tolist() if hasattr(value, 'tolist') else list(value)
        element = _element_type(field_type)[0]
        return [_to_plain(v, element, no_arr) for v in items]
    return value


def message_to_dict(msg, no_arr=False):
    """Convert a message to a dict in field order (rosidl_runtime_py's message_to_ordereddict)."""
    return {name: _to_plain(getattr(msg, name), ftype, no_arr)
            for name, ftype in msg.get_fields_and_field_types().items()}


def to_yaml(value):
    """Dump a plain value as block YAML in insertion order, as message_to_yaml does."""
    return yaml.dump(value, allow_unicode=True, width=sys.maxsize, default_flow_style=False,
                     sort_keys=False)


def message_to_yaml(msg, no_arr=False):
    """Convert a message to YAML (rosidl_runtime_py.message_to_yaml's format)."""
    return to_yaml(message_to_dict(msg, no_arr=no_arr))


_INTEGER_TYPES = {'int8', 'uint8', 'int16', 'uint16', 'int32', 'uint32', 'int64', 'uint64',
                  'char'}


def _primitive(element, value, where):
    try:
        if element in ('float', 'double'):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError
            return float(value)
        if element in _INTEGER_TYPES:
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError
            return value
        if element == 'boolean':
            if not isinstance(value, bool):
                raise TypeError
            return value
        if element == 'octet':
            return bytes([value]) if isinstance(value, int) else bytes(value)
        if element.startswith(('string', 'wstring')):
            return value if isinstance(value, str) else str(value)
    except (TypeError, ValueError):
        raise IntrospectError(f'{where}: {value!r} is not a valid {element}') from None
    raise IntrospectError(f'{where}: unsupported field type {element}')


def _message_class(element):
    pkg, name = element.split('/')[0], element.split('/')[-1]
    return get_interface(f'{pkg}/msg/{name}')


def set_message_fields(msg, values, where=''):
    """Fill msg from a dict (rosidl_runtime_py.set_message_fields); nested dicts and lists."""
    if values is None:
        return msg
    if not isinstance(values, dict):
        raise IntrospectError(f'{where or type(msg).__name__}: expected a mapping of field '
                              f'values, got {values!r}')
    fields = msg.get_fields_and_field_types()
    for name, value in values.items():
        path = f'{where}.{name}' if where else name
        if name not in fields:
            raise IntrospectError(f"{type(msg).__name__} has no field '{name}' "
                                  f"(fields: {', '.join(fields)})")
        element, kind = _element_type(fields[name])
        is_msg = '/' in element
        if kind is not None:
            if not isinstance(value, list):
                raise IntrospectError(f'{path}: expected a list, got {value!r}')
            if is_msg:
                cls = _message_class(element)
                new = [set_message_fields(cls(), v, f'{path}[{i}]') for i, v in enumerate(value)]
            else:
                new = [_primitive(element, v, f'{path}[{i}]') for i, v in enumerate(value)]
        elif is_msg:
            new = set_message_fields(type(getattr(msg, name))(), value, path)
        else:
            new = _primitive(element, value, path)
        try:
            setattr(msg, name, new)
        except (AssertionError, TypeError, ValueError) as e:
            raise IntrospectError(f'{path}: {value!r} rejected ({e})') from None
    return msg


def parse_yaml_values(text, what='values'):
    """Parse a YAML mapping given on the command line (as ros2cli's VALUES)."""
    if text is None or not text.strip():
        return {}
    try:
        values = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise IntrospectError(f'the {what} are not valid YAML: {e}') from None
    return values


# ---------------------------------------------------------------------------------------------
# Names

def is_hidden_name(name):
    """Tell whether a topic/service name has a token that starts with '_' (ros2cli's rule)."""
    return any(token.startswith('_') for token in name.split('/'))


def absolute_name(name):
    """Make a topic/node/service name absolute ('chatter' -> '/chatter')."""
    return name if name.startswith('/') else '/' + name


def valid_name(name, is_service=False):
    """Return the absolute form of a topic/service name; IntrospectError if it is invalid."""
    from rclpy.exceptions import InvalidServiceNameException, InvalidTopicNameException
    from rclpy.validate_full_topic_name import validate_full_topic_name
    name = absolute_name(name)
    try:
        validate_full_topic_name(name, is_service=is_service)
    except (InvalidTopicNameException, InvalidServiceNameException) as e:
        raise IntrospectError(str(e).split(', at ')[0]) from None
    return name


def full_node_name(name, namespace):
    """Join a node's namespace and name as ros2cli prints them."""
    return namespace.rstrip('/') + '/' + name


def split_node_name(full_name):
    """Split '/ns/name' into (name, namespace)."""
    full_name = absolute_name(full_name)
    namespace, _, name = full_name.rpartition('/')
    return name, namespace or '/'


# ---------------------------------------------------------------------------------------------
# Parameters (ros2param's conventions)

def _param_kinds():
    """Map each ParameterType to its ros2param type name, value field and `get` label."""
    from rcl_interfaces.msg import ParameterType as T
    return {
        T.PARAMETER_BOOL: ('boolean', 'bool_value', 'Boolean value is:'),
        T.PARAMETER_INTEGER: ('integer', 'integer_value', 'Integer value is:'),
        T.PARAMETER_DOUBLE: ('double', 'double_value', 'Double value is:'),
        T.PARAMETER_STRING: ('string', 'string_value', 'String value is:'),
        T.PARAMETER_BYTE_ARRAY: ('byte array', 'byte_array_value', 'Byte values are:'),
        T.PARAMETER_BOOL_ARRAY: ('boolean array', 'bool_array_value', 'Boolean values are:'),
        T.PARAMETER_INTEGER_ARRAY: ('integer array', 'integer_array_value',
                                    'Integer values are:'),
        T.PARAMETER_DOUBLE_ARRAY: ('double array', 'double_array_value', 'Double values are:'),
        T.PARAMETER_STRING_ARRAY: ('string array', 'string_array_value', 'String values are:'),
    }


def _param_type_names():
    from rcl_interfaces.msg import ParameterType as T
    names = {t: kind[0] for t, kind in _param_kinds().items()}
    names[T.PARAMETER_NOT_SET] = 'not set'
    return names


def parameter_value_to_python(pv):
    """Return the Python value of an rcl_interfaces/ParameterValue (arrays as lists)."""
    from rcl_interfaces.msg import ParameterType as T
    kind = _param_kinds().get(pv.type)
    if kind is None:
        return None
    value = getattr(pv, kind[1])
    if pv.type == T.PARAMETER_BYTE_ARRAY:
        return [b if isinstance(b, int) else ord(b) for b in value]
    return list(value) if pv.type >= T.PARAMETER_BOOL_ARRAY else value


def parameter_value_from_string(text):
    """Parse a command-line value as YAML into a ParameterValue (ros2param's rules)."""
    from rcl_interfaces.msg import ParameterType as T, ParameterValue
    pv = ParameterValue()
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text
    if isinstance(value, bool):
        pv.type, pv.bool_value = T.PARAMETER_BOOL, value
    elif isinstance(value, int):
        pv.type, pv.integer_value = T.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        pv.type, pv.double_value = T.PARAMETER_DOUBLE, value
    elif isinstance(value, list) and value and all(isinstance(v, bool) for v in value):
        pv.type, pv.bool_array_value = T.PARAMETER_BOOL_ARRAY, value
    elif isinstance(value, list) and value and all(
            isinstance(v, int) and not isinstance(v, bool) for v in value):
        pv.type, pv.integer_array_value = T.PARAMETER_INTEGER_ARRAY, value
    elif isinstance(value, list) and value and all(isinstance(v, float) for v in value):
        pv.type, pv.double_array_value = T.PARAMETER_DOUBLE_ARRAY, value
    elif isinstance(value, list) and value and all(isinstance(v, str) for v in value):
        pv.type, pv.string_array_value = T.PARAMETER_STRING_ARRAY, value
    else:
        pv.type = T.PARAMETER_STRING
        pv.string_value = value if isinstance(value, str) else text
    return pv


def format_parameter_get(pv):
    """Return ros2param get's line for a ParameterValue ('Integer value is: 5')."""
    from rcl_interfaces.msg import ParameterType as T
    if pv.type == T.PARAMETER_NOT_SET:
        return 'Parameter not set.'
    kind = _param_kinds().get(pv.type)
    if kind is None:
        raise IntrospectError(f"Unknown parameter type '{pv.type}'")
    return f'{kind[2]} {parameter_value_to_python(pv)}'


def insert_dotted(tree, name, value):
    """Insert 'a.b.c' = value into nested dicts, as ros2param dump does."""
    head, dot, rest = name.partition('.')
    if dot:
        insert_dotted(tree.setdefault(head, {}), rest, value)
    else:
        tree[name] = value


def parameters_yaml(node_name, names_values):
    """Return ros2param dump's YAML: {node: {ros__parameters: {...}}}, keys sorted."""
    params = {}
    for name, value in names_values:
        insert_dotted(params, name, value)
    return yaml.dump({node_name: {'ros__parameters': params}}, default_flow_style=False)


# ---------------------------------------------------------------------------------------------
# hz statistics (ros2topic hz's formulas)

def hz_stats(stamps, window):
    """Return (rate, min, max, std dev, window) of arrival times, as ros2topic hz computes."""
    deltas = [b - a for a, b in zip(stamps, stamps[1:])][-window:]
    n = len(deltas)
    if n == 0:
        return None
    mean = sum(deltas) / n
    rate = 1.0 / mean if mean > 0 else 0.0
    std_dev = math.sqrt(sum((d - mean) ** 2 for d in deltas) / n)
    return rate, min(deltas), max(deltas), std_dev, n + 1


def format_hz(stats):
    """Format hz_stats as ros2topic hz prints them (two lines)."""
    rate, lo, hi, std, n = stats
    return (f'average rate: {rate:.3f}\n'
            f'\tmin: {lo:.3f}s max: {hi:.3f}s std dev: {std:.5f}s window: {n}')


# ---------------------------------------------------------------------------------------------
# The graph (rclpy)

class Graph:
    """
    A hidden rclpy node in its own context, for graph queries and calls.

    Discovery over Fast DDS on localhost takes up to about 2.5 s here: listings spin the whole
    spin_time (discover), queries of one name return as soon as it is seen (wait_for).
    """

    SETTLE = 0.3  # s after a name is seen, for the rest of its endpoints to arrive

    def __init__(self, spin_time=3.0):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        self.rclpy = rclpy
        self.context = rclpy.Context()
        # Python's own SIGINT handling, so that Ctrl-C ends a command with KeyboardInterrupt.
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(
            f'_risouav_cli_{os.getpid()}', namespace='/', context=self.context,
            start_parameter_services=False, enable_rosout=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spin_time = spin_time
        self.deadline = time.monotonic() + spin_time

    def _snapshot(self):
        n = self.node
        return (sorted(n.get_node_names_and_namespaces()), sorted(n.get_topic_names_and_types()),
                sorted(n.get_service_names_and_types()))

    def discover(self):
        """
        Spin until spin_time has passed since the start (for listings).

        Then, while no other node has been seen or the graph is still changing, spin on (up
        to spin_time more): discovery comes in bursts, later on a loaded machine.
        """
        self.spin(self.deadline - time.monotonic())
        limit = self.deadline + self.spin_time
        last, since = self._snapshot(), time.monotonic()
        while time.monotonic() < limit:
            if len(last[0]) > 1 and time.monotonic() - since >= self.SETTLE:
                return
            self.spin(0.1)
            snapshot = self._snapshot()
            if snapshot != last:
                last, since = snapshot, time.monotonic()

    def wait_for(self, condition):
        """Spin until condition() holds or spin_time has passed; return whether it holds."""
        if condition():
            return True
        if self.spin(self.deadline - time.monotonic(), condition):
            self.spin(self.SETTLE)
            return True
        return False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        """Destroy the node and shut the context down."""
        self.executor.shutdown(timeout_sec=0.5)
        self.node.destroy_node()
        self.context.try_shutdown()

    def spin(self, seconds, until=None):
        """Spin for up to `seconds` (None: forever), or until until() is true; return it."""
        deadline = None if seconds is None else time.monotonic() + seconds
        while True:
            if until is not None and until():
                return True
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return until() if until is not None else False
            self.executor.spin_once(timeout_sec=0.05 if left is None else min(0.05, left))

    def call(self, client, request, timeout):
        """Call a service and return the response; IntrospectError on timeout."""
        future = client.call_async(request)
        if not self.spin(timeout, future.done):
            client.remove_pending_request(future)
            raise IntrospectError(f"no response from '{client.srv_name}' within {timeout} s")
        return future.result()

    # --- nodes

    def nodes(self, include_hidden=False):
        """Return the sorted full names of the nodes in the graph."""
        names = [full_node_name(n, ns) for n, ns in self.node.get_node_names_and_namespaces()
                 if include_hidden or not n.startswith('_')]
        return sorted(names)

    def find_node(self, full_name):
        """Return (name, namespace, count) of a node; IntrospectError if it is not there."""
        full_name = absolute_name(full_name)
        self.wait_for(lambda: full_name in self.nodes(include_hidden=True))
        count = self.nodes(include_hidden=True).count(full_name)
        if not count:
            raise IntrospectError(f"Unable to find node '{full_name}'")
        name, namespace = split_node_name(full_name)
        return name, namespace, count

    def node_info(self, full_name, include_hidden=False):
        """Return ros2node info's text block of a node."""
        from rclpy.action import graph as action_graph
        name, namespace, count = self.find_node(full_name)
        n = self.node
        sections = [
            ('Subscribers', n.get_subscriber_names_and_types_by_node(name, namespace)),
            ('Publishers', n.get_publisher_names_and_types_by_node(name, namespace)),
            ('Service Servers', n.get_service_names_and_types_by_node(name, namespace)),
            ('Service Clients', n.get_client_names_and_types_by_node(name, namespace)),
            ('Action Servers', action_graph.get_action_server_names_and_types_by_node(
                n, name, namespace)),
            ('Action Clients', action_graph.get_action_client_names_and_types_by_node(
                n, name, namespace)),
        ]
        lines = []
        if count > 1:
            lines.append(f'There are {count} nodes in the graph with the exact name '
                         f'"{absolute_name(full_name)}". You are seeing information about only '
                         'one of them.')
        lines.append(absolute_name(full_name))
        for title, entries in sections:
            lines.append(f'  {title}:')
            shown = [f'    {t}: {", ".join(types)}' for t, types in sorted(entries)
                     if include_hidden or not is_hidden_name(t)]
            # ros2node prints an empty section as one empty line
            lines.extend(shown or [''])
        return '\n'.join(lines)

    # --- topics

    def topics(self, include_hidden=False):
        """Return sorted [(topic, [types])]."""
        return sorted((t, list(types)) for t, types in self.node.get_topic_names_and_types()
                      if include_hidden or not is_hidden_name(t))

    def topic_types(self, topic):
        """Return the types of a topic, or [] if it is not in the graph (after spin_time)."""
        topic = valid_name(topic)
        self.wait_for(lambda: topic in dict(self.topics(include_hidden=True)))
        return dict(self.topics(include_hidden=True)).get(topic, [])

    def topic_info(self, topic, verbose=False):
        """Return ros2topic info's text for a topic."""
        topic = valid_name(topic)
        types = self.topic_types(topic)
        if not types:
            raise IntrospectError(f"Unknown topic '{topic}'")
        end = '\n\n' if verbose else '\n'
        if verbose:
            # an endpoint is discovered before its node's name (ros_discovery_info) arrives:
            # wait for the names rather than print _NODE_NAME_UNKNOWN_ (bounded by spin_time)
            self.wait_for(lambda: UNKNOWN_NODE not in {
                i.node_name for i in self.node.get_publishers_info_by_topic(topic)
                + self.node.get_subscriptions_info_by_topic(topic)})
        out = ['Type: ' + (types[0] if len(types) == 1 else str(types)) + end]
        out.append(f'Publisher count: {self.node.count_publishers(topic)}' + end)
        if verbose:
            out += [str(info) + end for info in self.node.get_publishers_info_by_topic(topic)]
        out.append(f'Subscription count: {self.node.count_subscribers(topic)}' + end)
        if verbose:
            out += [str(info) + end for info in self.node.get_subscriptions_info_by_topic(topic)]
        return ''.join(out).rstrip('\n')

    def resolve_topic_type(self, topic, type_str):
        """Return the message class for a topic: the given type, else the graph's."""
        if type_str:
            cls = get_interface(type_str)
            self.topic_types(topic)  # discover the publishers, for the QoS
            return cls
        types = self.topic_types(topic)
        if not types:
            raise IntrospectError(f"Could not determine the type for the passed topic "
                                  f"'{absolute_name(topic)}' (is it published?)")
        if len(types) > 1:
            raise IntrospectError(f"topic '{topic}' has several types ({', '.join(types)}): "
                                  'pass one')
        return get_interface(types[0])

    def subscriber_qos(self, topic, reliability=None, durability=None, depth=10):
        """Return a QoS that matches the topic's publishers unless given (as ros2 echo)."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        pubs = self.node.get_publishers_info_by_topic(valid_name(topic))
        if reliability is None:
            all_reliable = pubs and all(
                p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
            reliability = 'reliable' if all_reliable else 'best_effort'
        if durability is None:
            all_latched = pubs and all(
                p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
            durability = 'transient_local' if all_latched else 'volatile'
        return QoSProfile(
            depth=depth,
            reliability={'reliable': ReliabilityPolicy.RELIABLE,
                         'best_effort': ReliabilityPolicy.BEST_EFFORT}[reliability],
            durability={'volatile': DurabilityPolicy.VOLATILE,
                        'transient_local': DurabilityPolicy.TRANSIENT_LOCAL}[durability])

    def echo(self, topic, type_str=None, times=None, reliability=None, durability=None,
             no_arr=False, field=None, timeout=None, out=None):
        """Print each message as YAML then '---'; return the number printed."""
        out = out or sys.stdout
        topic = valid_name(topic)
        cls = self.resolve_topic_type(topic, type_str)
        path = [f for f in field.split('.') if f] if field else []
        if path:  # check the field path against the type before waiting for data
            probe = cls()
            for f in path:
                if not is_message(probe) or f not in probe.get_fields_and_field_types():
                    raise IntrospectError(f"Invalid field '{field}' for {cls.__name__}")
                probe = getattr(probe, f)
        count = [0]

        def on_message(msg):
            if times is not None and count[0] >= times:
                return
            value = msg
            for f in path:
                value = getattr(value, f)
            if is_message(value):
                text = message_to_yaml(value, no_arr=no_arr)
            else:
                plain = _to_plain(value)
                text = to_yaml(plain) if isinstance(plain, (list, dict)) else f'{plain}\n'
            out.write(text + '---\n')
            out.flush()
            count[0] += 1

        qos = self.subscriber_qos(topic, reliability, durability)
        self.node.create_subscription(cls, topic, on_message, qos)
        self.spin(timeout, (lambda: count[0] >= times) if times is not None else None)
        if timeout is not None and count[0] == 0:
            raise IntrospectError(f"no message on '{topic}' within {timeout} s")
        return count[0]

    def hz(self, topic, type_str=None, window=10000, duration=None, out=None):
        """Print ros2topic hz's rate statistics once a second; return the messages counted."""
        out = out or sys.stdout
        topic = valid_name(topic)
        cls = self.resolve_topic_type(topic, type_str)
        stamps = []
        received = [0]

        def on_message(_raw):
            received[0] += 1
            stamps.append(time.monotonic())
            del stamps[:-(window + 1)]

        qos = self.subscriber_qos(topic)
        self.node.create_subscription(cls, topic, on_message, qos, raw=True)
        end = None if duration is None else time.monotonic() + duration
        printed_at = -1
        while end is None or time.monotonic() < end:
            step = 1.0 if end is None else min(1.0, end - time.monotonic())
            self.spin(max(step, 0.0))
            stats = hz_stats(stamps, window)
            if stats is not None and received[0] != printed_at:
                out.write(format_hz(stats) + '\n')
                out.flush()
                printed_at = received[0]
        if received[0] < 2:
            raise IntrospectError(f"fewer than two messages on '{topic}' within {duration} s")
        return received[0]

    # --- services

    def services(self, include_hidden=False):
        """Return sorted [(service, [types])]."""
        return sorted((s, list(types)) for s, types in self.node.get_service_names_and_types()
                      if include_hidden or not is_hidden_name(s))

    def service_call(self, service, type_str, values, timeout=10.0, out=None):
        """Call a service with a request filled from a dict; print as ros2service call does."""
        out = out or sys.stdout
        service = valid_name(service, is_service=True)
        cls = get_interface(type_str, 'srv')
        request = set_message_fields(cls.Request(), values)
        client = self.node.create_client(cls, service)
        if not client.wait_for_service(timeout_sec=timeout):
            raise IntrospectError(f"service '{service}' not available within {timeout} s")
        out.write(f'requester: making request: {request!r}\n\n')
        out.flush()
        response = self.call(client, request, timeout)
        out.write(f'response:\n{response!r}\n\n')
        out.flush()
        return response

    # --- parameters

    def _param_client(self, node_name, srv, timeout):
        from rcl_interfaces import srv as rcl_srv
        cls = getattr(rcl_srv, srv)
        snake = ''.join('_' + c.lower() if c.isupper() else c for c in srv).lstrip('_')
        client = self.node.create_client(cls, f'{node_name}/{snake}')
        if not client.wait_for_service(timeout_sec=timeout):
            raise IntrospectError(f"node '{node_name}' offers no parameter services "
                                  f"({snake} not available within {timeout} s)")
        return client, cls

    def list_parameters(self, node_name, timeout=5.0):
        """Return the sorted parameter names of a node."""
        client, cls = self._param_client(node_name, 'ListParameters', timeout)
        response = self.call(client, cls.Request(), timeout)
        return sorted(response.result.names)

    def describe_parameters(self, node_name, names, timeout=5.0):
        """Return the ParameterDescriptors of names."""
        client, cls = self._param_client(node_name, 'DescribeParameters', timeout)
        return list(self.call(client, cls.Request(names=list(names)), timeout).descriptors)

    def get_parameters(self, node_name, names, timeout=5.0):
        """Return the ParameterValues of names."""
        client, cls = self._param_client(node_name, 'GetParameters', timeout)
        return list(self.call(client, cls.Request(names=list(names)), timeout).values)

    def set_parameter(self, node_name, name, value_text, timeout=5.0):
        """Set one parameter from its command-line text; return the SetParametersResult."""
        from rcl_interfaces.msg import Parameter
        client, cls = self._param_client(node_name, 'SetParameters', timeout)
        param = Parameter(name=name, value=parameter_value_from_string(value_text))
        return self.call(client, cls.Request(parameters=[param]), timeout).results[0]

    def param_list(self, node_name=None, param_type=False, timeout=5.0):
        """Return ros2param list's lines (all non-hidden nodes when node_name is None)."""
        if node_name is not None:
            self.find_node(node_name)
            targets = [absolute_name(node_name)]
        else:
            self.discover()
            services = dict(self.services(include_hidden=True))
            targets = [n for n in self.nodes() if n + '/list_parameters' in services]
        names_type = _param_type_names()
        lines = []
        for target in targets:
            names = self.list_parameters(target, timeout)
            if node_name is None:
                lines.append(f'{target}:')
            if param_type:
                kinds = [d.type for d in self.describe_parameters(target, names, timeout)]
                lines += [f'  {n} (type: {names_type.get(k, k)})' for n, k in zip(names, kinds)]
            else:
                lines += [f'  {n}' for n in names]
        return lines


def run_command(func, prog):
    """Run func() -> exit code; an IntrospectError prints on stderr and gives 1, Ctrl-C 0."""
    try:
        return func() or 0
    except IntrospectError as e:
        print(f'{prog}: {e}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    except Exception as e:
        # rclpy's own rejections (an invalid topic or node name, ...) are the user's errors
        if not type(e).__module__.startswith('rclpy'):
            raise
        print(f'{prog}: {e}', file=sys.stderr)
        return 1
