"""
A small launcher for ROS 2 YAML launch files (the launch packages are not installable here).

It reads the same files `ros2 launch` reads: a top-level `launch:` list of `arg` (name,
default), `node` (pkg, exec, name, namespace, param [name/value or from: file], remap
[from/to], args, ros_args, output) and `executable` (cmd, name, cwd, env) entries, with the
substitutions $(var x), $(env X [default]), $(find-pkg-share pkg), $(find-pkg-prefix pkg) and
launch's boolean $(not x), $(and x y), $(or x y).
Each node runs as its own process; output lines are prefixed with the process name and kept.
Shutdown follows launch: SIGINT, SIGTERM after 5 s, SIGKILL after 5 s more; exit codes are
reported. `respawn: true` works as in launch_ros: a process that exits is started again after
`respawn_delay` s (default 0) unless the launch is shutting down; respawns are counted. Every
process is its own process group, and shutdown SIGKILLs each group at the end, so nothing a
process started outlives the launch. No rclpy import: this is process management only. The
command line (`risouav launch FILE`) is risouav_bridge.cli.launch.
"""

import argparse
import os
import re
import shlex
import signal
import socket
import subprocess
import threading
import time

import yaml

from risouav_planner.errors import RisouavError

from risouav_bridge.run import values

MISSION_LAUNCH_FILE = 'mission.launch.yaml'
SIGINT_TIMEOUT = 5.0
SIGTERM_TIMEOUT = 5.0
# the innermost $(...) first: its arguments hold no ')' and no '$('
_SUBST = re.compile(r'\$\(([^\s()$]+)(?:\s+((?:[^)$]|\$(?!\())*))?\)')
# launch's $(not x), $(and x y), $(or x y): (number of values, function)
_LOGIC = {'not': (1, lambda a: not a), 'and': (2, lambda a, b: a and b),
          'or': (2, lambda a, b: a or b)}
_KNOWN = {
    'arg': {'name', 'default', 'description', 'choices'},
    'node': {'pkg', 'exec', 'name', 'namespace', 'param', 'remap', 'args', 'ros_args',
             'output', 'respawn', 'respawn_delay', 'env', 'launch-prefix', 'if', 'unless'},
    'executable': {'cmd', 'name', 'cwd', 'env', 'output', 'shell', 'args', 'if', 'unless',
                   'respawn', 'respawn_delay'},
}


def _boolean(text, what, where):
    """Read a boolean value of a substitution as launch does (true/false/1/0, any case)."""
    try:
        return values.boolean(text)
    except argparse.ArgumentTypeError as exc:
        raise RisouavError(f'$({what}) takes true/false: {exc}', where) from None


def ament_prefixes():
    """Return the install prefixes on AMENT_PREFIX_PATH, in search order."""
    return [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]


def find_package_prefix(pkg):
    """Install prefix of an ament package (its resource index marker), as ament_index does."""
    for prefix in ament_prefixes():
        if os.path.exists(os.path.join(prefix, 'share', 'ament_index', 'resource_index',
                                       'packages', pkg)):
            return prefix
    raise RisouavError(f'package {pkg!r} not found on AMENT_PREFIX_PATH')


def launch_file_path(name=MISSION_LAUNCH_FILE):
    """Return the path of an installed launch file of risouav_bridge (default: the mission)."""
    return os.path.join(find_package_prefix('risouav_bridge'), 'share', 'risouav_bridge',
                        'launch', name)


def free_udp_port():
    """Return a UDP port that is free on localhost now (for a launch argument)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def find_executable(pkg, executable):
    """Path of <prefix>/lib/<pkg>/<executable>, where `ros2 run` looks."""
    path = os.path.join(find_package_prefix(pkg), 'lib', pkg, executable)
    if not os.access(path, os.X_OK):
        raise RisouavError(f'executable {executable!r} not found in package {pkg!r} ({path})')
    return path


class LaunchDescription:
    """A parsed launch file: resolved args and the list of process specs."""

    def __init__(self, path, arguments=None):
        self.path = os.path.abspath(path)
        try:
            with open(self.path) as f:
                data = yaml.safe_load(f)
        except (OSError, yaml.YAMLError) as exc:
            raise RisouavError(f'cannot read launch file: {exc}', self.path)
        if not isinstance(data, dict) or not isinstance(data.get('launch'), list):
            raise RisouavError('expected a top-level `launch:` list', self.path)
        given = dict(arguments or {})
        self.args = {}
        self.processes = []
        for i, entry in enumerate(data['launch']):
            where = f'{self.path}: launch[{i}]'
            if not isinstance(entry, dict) or len(entry) != 1:
                raise RisouavError('each entry is a one-key mapping (arg/node/executable)', where)
            kind, body = next(iter(entry.items()))
            if kind not in _KNOWN:
                raise RisouavError(f'unsupported entry {kind!r}', where)
            unknown = set(body) - _KNOWN[kind]
            if unknown:
                raise RisouavError(f'unknown keys {sorted(unknown)} in {kind}', where)
            if kind == 'arg':
                name = body['name']
                if name in given:
                    self.args[name] = str(given.pop(name))
                elif 'default' in body:
                    self.args[name] = self.substitute(str(body['default']), where)
                else:
                    raise RisouavError(f'launch argument {name!r} has no default and was '
                                       'not given', where)
            elif not self._condition(body, where):
                continue
            elif kind == 'node':
                self.processes.append(self._node(body, where))
            else:
                self.processes.append(self._executable(body, where))
        if given:
            raise RisouavError(f'unknown launch arguments {sorted(given)}', self.path)

    def substitute(self, text, where):
        """Resolve $(var), $(env), $(find-pkg-share), $(find-pkg-prefix) in text."""
        def repl(match):
            what, rest = match.group(1), (match.group(2) or '').strip()
            if what == 'var':
                if rest not in self.args:
                    raise RisouavError(f'undefined launch argument $(var {rest})', where)
                return self.args[rest]
            if what == 'env':
                name, _, default = rest.partition(' ')
                if name not in os.environ and not _:
                    raise RisouavError(f'environment variable {name} is not set', where)
                return os.environ.get(name, default)
            if what == 'find-pkg-share':
                return os.path.join(find_package_prefix(rest), 'share', rest)
            if what == 'find-pkg-prefix':
                return find_package_prefix(rest)
            if what in _LOGIC:  # launch's boolean substitutions: 'true' or 'false'
                values = [_boolean(v, what, where) for v in rest.split()]
                if len(values) != _LOGIC[what][0]:
                    raise RisouavError(f'$({what}) takes {_LOGIC[what][0]} value(s), got '
                                       f'{rest!r}', where)
                return str(_LOGIC[what][1](*values)).lower()
            raise RisouavError(f'unsupported substitution $({what})', where)
        previous = None
        while previous != text:  # nested substitutions resolve inside out
            previous, text = text, _SUBST.sub(repl, text)
        return text

    def _condition(self, body, where):
        """Evaluate launch's `if` / `unless` attributes (true/false/1/0, case-insensitive)."""
        result = True
        for key, want in (('if', True), ('unless', False)):
            if key in body:
                result = result and self._flag(body[key], key, where) == want
        return result

    def _flag(self, value, key, where):
        """Read a boolean attribute: true/false/1/0 after substitution, case-insensitive."""
        text = self.substitute(str(value), where).strip().lower()
        if text not in ('true', 'false', '1', '0'):
            raise RisouavError(f'`{key}` must be true/false, got {text!r}', where)
        return text in ('true', '1')

    def _value(self, value, where):
        if isinstance(value, str):
            return self.substitute(value, where)
        if isinstance(value, list):
            return [self._value(v, where) for v in value]
        return value

    def _node(self, body, where):
        for key in ('pkg', 'exec'):
            if key not in body:
                raise RisouavError(f'node needs `{key}`', where)
        pkg = self.substitute(str(body['pkg']), where)
        exe = self.substitute(str(body['exec']), where)
        name = self.substitute(str(body.get('name', exe)), where)
        cmd = [find_executable(pkg, exe)]
        cmd += shlex.split(self.substitute(str(body.get('args', '')), where))
        ros = ['--ros-args', '-r', f'__node:={name}']
        if body.get('namespace'):
            ros += ['-r', f'__ns:={self.substitute(str(body["namespace"]), where)}']
        for param in body.get('param', []) or []:
            if 'from' in param:
                ros += ['--params-file', self.substitute(str(param['from']), where)]
            else:
                value = self._value(param['value'], where)
                if isinstance(value, str):
                    text = value  # as launch_ros: the substituted text is read as YAML by rcl
                else:
                    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 20)
                    text = text.strip().removesuffix('...').strip()
                ros += ['-p', f'{param["name"]}:={text}']
        for remap in body.get('remap', []) or []:
            ros += ['-r', f'{self.substitute(str(remap["from"]), where)}:='
                          f'{self.substitute(str(remap["to"]), where)}']
        ros += shlex.split(self.substitute(str(body.get('ros_args', '')), where))
        env = {str(e['name']): self.substitute(str(e['value']), where)
               for e in body.get('env', []) or []}
        return ProcessSpec(name, cmd + ros, env=env, **self._respawn(body, where))

    def _respawn(self, body, where):
        """launch_ros's respawn (bool, may be a substitution) and respawn_delay (s >= 0)."""
        respawn = self._flag(body.get('respawn', 'false'), 'respawn', where)
        try:
            delay = float(self.substitute(str(body.get('respawn_delay', 0.0)), where))
        except ValueError:
            delay = -1.0
        if not delay >= 0.0:
            raise RisouavError(f'`respawn_delay` must be a number >= 0, got '
                               f'{body.get("respawn_delay")!r}', where)
        return {'respawn': respawn, 'respawn_delay': delay}

    def _executable(self, body, where):
        if 'cmd' not in body:
            raise RisouavError('executable needs `cmd`', where)
        cmd = shlex.split(self.substitute(str(body['cmd']), where))
        cmd += shlex.split(self.substitute(str(body.get('args', '')), where))
        name = self.substitute(str(body.get('name', os.path.basename(cmd[0]))), where)
        env = {str(e['name']): self.substitute(str(e['value']), where)
               for e in body.get('env', []) or []}
        cwd = self.substitute(str(body['cwd']), where) if body.get('cwd') else None
        return ProcessSpec(name, cmd, env=env, cwd=cwd, **self._respawn(body, where))


class ProcessSpec:
    """One process to start: name, argv, extra environment, working directory, respawn."""

    def __init__(self, name, cmd, env=None, cwd=None, respawn=False, respawn_delay=0.0):
        self.name = name
        self.cmd = cmd
        self.env = env or {}
        self.cwd = cwd
        self.respawn = respawn
        self.respawn_delay = respawn_delay

    def __repr__(self):
        return f'ProcessSpec({self.name!r}, {self.cmd!r})'


class RunningProcess:
    """A started process, its prefixed output lines and its exit code."""

    def __init__(self, spec, echo, sink):
        self.spec = spec
        self.name = spec.name
        self.lines = []
        self._cond = threading.Condition()
        env = dict(os.environ)
        env.update(spec.env)
        env['PYTHONUNBUFFERED'] = '1'
        env.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')
        self.popen = subprocess.Popen(
            spec.cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            cwd=spec.cwd, env=env, text=True, errors='replace', start_new_session=True)
        self._echo = echo
        self._sink = sink
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.popen.stdout:
            line = line.rstrip('\n')
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()
            if self._sink is not None:
                self._sink(self.name, line)
            if self._echo:
                print(f'[{self.name}] {line}', flush=True)
        with self._cond:
            self._cond.notify_all()

    @property
    def returncode(self):
        """Exit code, or None while running (negative: killed by that signal)."""
        return self.popen.poll()

    @property
    def output(self):
        """Everything the process printed so far."""
        with self._cond:
            return '\n'.join(self.lines)

    def wait_for_output(self, text, timeout):
        """Block until a line containing text (str or compiled regex) appears; return it."""
        deadline = time.monotonic() + timeout
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    if (text.search(line) if hasattr(text, 'search') else text in line):
                        return line
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if left <= 0 or (self.popen.poll() is not None and not self._reader.is_alive()):
                    return None
                self._cond.wait(min(left, 0.2))

    def signal(self, sig):
        """Send a signal to the process group (the process and anything it started)."""
        try:
            os.killpg(self.popen.pid, sig)
        except ProcessLookupError:
            pass

    def join_output(self, timeout=2.0):
        """Wait until the output reader has drained the pipe."""
        self._reader.join(timeout)


class Launch:
    """Starts the processes of a LaunchDescription and shuts them down like launch does."""

    def __init__(self, description, echo=True, sink=None):
        self.description = description
        self.echo = echo
        self.sink = sink
        self.processes = {}
        self.respawns = {}  # name -> times started again by respawn
        self.shutting_down = False
        self._lock = threading.RLock()
        self._exited_at = {}  # name -> monotonic time a respawning process was seen exited
        self._supervisor = None

    def start(self, only=None):
        """Start every process (or those named in `only`), in file order."""
        with self._lock:
            for spec in self.description.processes:
                if only is None or spec.name in only:
                    if spec.name in self.processes:
                        raise RisouavError(f'two processes named {spec.name!r}',
                                           self.description.path)
                    self.processes[spec.name] = RunningProcess(spec, self.echo, self.sink)
        if self._supervisor is None and any(p.spec.respawn for p in self.processes.values()):
            self._supervisor = threading.Thread(target=self._supervise, daemon=True)
            self._supervisor.start()
        return self

    def restart(self, name):
        """Start a process again (after it exited or was killed)."""
        with self._lock:
            spec = self.processes[name].spec
            self._exited_at.pop(name, None)
            self.processes[name] = RunningProcess(spec, self.echo, self.sink)
            return self.processes[name]

    def _supervise(self):
        """Start respawning processes again respawn_delay s after they exit, as launch does."""
        while not self.shutting_down:
            now = time.monotonic()
            with self._lock:
                for name, proc in list(self.processes.items()):
                    if not proc.spec.respawn or proc.returncode is None:
                        continue
                    seen = self._exited_at.setdefault(name, now)
                    if now - seen >= proc.spec.respawn_delay and not self.shutting_down:
                        line = (f'exited with {proc.returncode}; respawning after '
                                f'{proc.spec.respawn_delay:g} s')
                        if self.sink is not None:
                            self.sink('launcher', f'{name} {line}')
                        if self.echo:
                            print(f'[launcher] {name} {line}', flush=True)
                        self.restart(name)
                        self.respawns[name] = self.respawns.get(name, 0) + 1
            time.sleep(0.05)

    def __getitem__(self, name):
        return self.processes[name]

    def exited(self):
        """Names of processes that have exited."""
        return [n for n, p in self.processes.items() if p.returncode is not None]

    def shutdown(self, sigint_timeout=SIGINT_TIMEOUT, sigterm_timeout=SIGTERM_TIMEOUT):
        """SIGINT all, SIGTERM after sigint_timeout, SIGKILL after sigterm_timeout; codes."""
        with self._lock:
            self.shutting_down = True  # no respawn from now on
        if self._supervisor is not None:
            self._supervisor.join(2.0)
        running = [p for p in self.processes.values() if p.returncode is None]
        for sig, timeout in ((signal.SIGINT, sigint_timeout),
                             (signal.SIGTERM, sigterm_timeout), (signal.SIGKILL, 5.0)):
            if not running:
                break
            for p in running:
                p.signal(sig)
            deadline = time.monotonic() + timeout
            while running and time.monotonic() < deadline:
                running = [p for p in running if p.popen.poll() is None]
                time.sleep(0.02)
        for p in self.processes.values():
            try:
                p.popen.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                pass
            p.signal(signal.SIGKILL)  # anything the process left behind in its group
            p.join_output()
        return {n: p.returncode for n, p in self.processes.items()}

    def kill(self):
        """SIGKILL every process group now (the last resort when shutdown itself failed)."""
        self.shutting_down = True
        for p in list(self.processes.values()):
            p.signal(signal.SIGKILL)


def parse_launch_arguments(items):
    """['name:=value', ...] -> dict, as `ros2 launch` takes them."""
    out = {}
    for item in items:
        name, sep, value = item.partition(':=')
        if not sep:
            raise RisouavError(f'launch arguments are name:=value, got {item!r}')
        out[name] = value
    return out
