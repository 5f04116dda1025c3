"""The YAML launcher: parsing, substitutions, process output, launch's shutdown order."""

import os
import signal
import sys
import textwrap
import time

import pytest

from risouav_bridge.run.launcher import Launch, LaunchDescription, parse_launch_arguments
from risouav_planner.errors import RisouavError


def write(tmp_path, text):
    path = tmp_path / 'test.launch.yaml'
    path.write_text(textwrap.dedent(text))
    return str(path)


def test_node_entry_becomes_ros_args(tmp_path):
    path = write(tmp_path, """
        launch:
        - arg: {name: rate, default: '20.0'}
        - arg: {name: ns, default: uav}
        - node:
            pkg: risouav_planner
            exec: route_listener
            name: listener
            namespace: /$(var ns)
            param:
            - {name: rate, value: $(var rate)}
            - {name: point, value: [1.0, 2.5]}
            - {name: label, value: 'a b'}
            - {from: $(find-pkg-share risouav_planner)/package.xml}
            remap:
            - {from: route_in, to: /ambulance/route}
        """)
    desc = LaunchDescription(path, {'rate': '50.0'})
    (spec,) = desc.processes
    assert spec.cmd[0].endswith('lib/risouav_planner/route_listener')
    args = spec.cmd[spec.cmd.index('--ros-args'):]
    assert ['-r', '__node:=listener'] == args[1:3]
    assert '__ns:=/uav' in args
    assert 'rate:=50.0' in args and 'point:=[1.0, 2.5]' in args and 'label:=a b' in args
    assert 'route_in:=/ambulance/route' in args
    assert any(a.endswith('share/risouav_planner/package.xml') for a in args)


@pytest.mark.parametrize('body, problem', [
    ('- node: {exec: x}', 'needs `pkg`'),
    ('- node: {pkg: risouav_planner, exec: nope}', 'not found'),
    ('- node: {pkg: no_such_pkg, exec: x}', 'not found'),
    ('- nodes: {pkg: a}', 'unsupported entry'),
    ('- node: {pkg: risouav_planner, exec: route_listener, parm: []}', 'unknown keys'),
    ('- executable: {cmd: "echo $(var missing)"}', 'undefined launch argument'),
    ('- arg: {name: needed}', 'no default'),
])
def test_bad_launch_files_say_what_is_wrong(tmp_path, body, problem):
    path = write(tmp_path, 'launch:\n' + body + '\n')
    with pytest.raises(RisouavError, match=problem):
        LaunchDescription(path)


def test_unknown_argument_and_bad_syntax():
    with pytest.raises(RisouavError, match='name:=value'):
        parse_launch_arguments(['rate=3'])


def test_processes_run_output_is_collected_and_shutdown_escalates(tmp_path):
    stubborn = tmp_path / 'stubborn.py'
    stubborn.write_text(textwrap.dedent("""
        import signal, time
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print('stubborn up', flush=True)
        while True:
            time.sleep(0.1)
        """))
    polite = tmp_path / 'polite.py'
    # SIGINT's handler set here: a child inherits an ignored SIGINT from a shell's background
    # job (Python then leaves it ignored), and a node sets its own (rclpy does)
    polite.write_text(textwrap.dedent("""
        import signal, time
        signal.signal(signal.SIGINT, signal.default_int_handler)
        try:
            print('polite up', flush=True)
            while True:
                time.sleep(0.1)
        except KeyboardInterrupt:
            print('bye', flush=True)
        """))
    path = write(tmp_path, f"""
        launch:
        - executable: {{cmd: {sys.executable} {polite}, name: polite}}
        - executable: {{cmd: {sys.executable} {stubborn}, name: stubborn,
                        env: [{{name: FOO, value: bar}}]}}
        """)
    launch = Launch(LaunchDescription(path), echo=False).start()
    try:
        assert launch['polite'].wait_for_output('polite up', 10)
        assert launch['stubborn'].wait_for_output('stubborn up', 10)
    finally:
        codes = launch.shutdown(sigint_timeout=5.0, sigterm_timeout=5.0)  # a busy CI core
    assert codes['polite'] == 0
    assert 'bye' in launch['polite'].output
    assert codes['stubborn'] == -signal.SIGTERM
    for proc in launch.processes.values():
        with pytest.raises(ProcessLookupError):
            os.kill(proc.popen.pid, 0)


def test_if_and_unless_select_entries(tmp_path):
    path = write(tmp_path, """
        launch:
        - arg: {name: sim, default: 'true'}
        - executable: {cmd: echo a, name: a, if: $(var sim)}
        - executable: {cmd: echo b, name: b, unless: $(var sim)}
        """)
    assert [p.name for p in LaunchDescription(path).processes] == ['a']
    assert [p.name for p in LaunchDescription(path, {'sim': 'False'}).processes] == ['b']
    with pytest.raises(RisouavError, match='true/false'):
        LaunchDescription(path, {'sim': 'maybe'})


def test_respawn_restarts_after_delay_until_shutdown(tmp_path):
    """A respawning process is started again respawn_delay s after each exit, counted."""
    starts = tmp_path / 'starts'
    brief = tmp_path / 'brief.py'
    brief.write_text(textwrap.dedent(f"""
        import time
        with open({str(starts)!r}, 'a') as f:
            f.write(f'{{time.monotonic()}}\\n')
        print('brief up', flush=True)
        time.sleep(0.3)
        """))
    path = write(tmp_path, f"""
        launch:
        - arg: {{name: again, default: 'true'}}
        - executable: {{cmd: {sys.executable} {brief}, name: brief, respawn: $(var again),
                        respawn_delay: 1.0}}
        - executable: {{cmd: {sys.executable} {brief}, name: once}}
        """)
    (spec, once) = LaunchDescription(path).processes
    assert spec.respawn and spec.respawn_delay == 1.0 and not once.respawn
    launch = Launch(LaunchDescription(path, {'again': 'true'}), echo=False).start(only={'brief'})
    try:
        def started():   # runs that wrote their start (a respawn counts before it writes)
            return len(starts.read_text().split()) if starts.exists() else 0

        # stop while a run is up: the next start is >= 1.3 s away (0.3 s run, 1 s delay)
        wait = time.monotonic() + 60
        while not (launch.respawns.get('brief', 0) >= 2 and
                   started() == launch.respawns['brief'] + 1) and time.monotonic() < wait:
            time.sleep(0.05)
        assert launch.respawns.get('brief', 0) >= 2, launch.respawns
    finally:
        launch.shutdown(sigint_timeout=1.0, sigterm_timeout=1.0)
    count = launch.respawns['brief']
    time.sleep(2.0)  # past respawn_delay: nothing starts after the shutdown
    times = [float(t) for t in starts.read_text().split()]
    assert len(times) == count + 1, (times, count)
    gaps = [b - a for a, b in zip(times, times[1:])]
    # each run lives 0.3 s (plus interpreter start-up), then waits the 1 s respawn_delay
    assert all(g >= 1.3 for g in gaps), gaps
    assert launch.respawns['brief'] == count


def test_bad_respawn_values(tmp_path):
    for body, problem in (('respawn: maybe', 'true/false'), ('respawn_delay: -1', '>= 0'),
                          ('respawn_delay: soon', '>= 0')):
        path = write(tmp_path, f'launch:\n- executable: {{cmd: echo a, {body}}}\n')
        with pytest.raises(RisouavError, match=problem):
            LaunchDescription(path)


def test_shutdown_leaves_nothing_of_a_process_group(tmp_path):
    """A grandchild a process started (same group) is gone after shutdown too."""
    parent = tmp_path / 'parent.py'
    pidfile = tmp_path / 'child.pid'
    parent.write_text(textwrap.dedent(f"""
        import signal, subprocess, sys, time
        child = subprocess.Popen([sys.executable, '-c',
                                  'import signal, time; signal.signal(signal.SIGINT, '
                                  'signal.SIG_IGN); signal.signal(signal.SIGTERM, '
                                  'signal.SIG_IGN); time.sleep(600)'])
        open({str(pidfile)!r}, 'w').write(str(child.pid))
        print('parent up', flush=True)
        time.sleep(600)
        """))
    path = write(tmp_path, f"""
        launch:
        - executable: {{cmd: {sys.executable} {parent}, name: parent}}
        """)
    launch = Launch(LaunchDescription(path), echo=False).start()
    try:
        assert launch['parent'].wait_for_output('parent up', 10)
        child = int(pidfile.read_text())
        assert os.getpgid(child) == launch['parent'].popen.pid != os.getpgid(0)
    finally:
        launch.shutdown(sigint_timeout=0.5, sigterm_timeout=0.5)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and _alive(child):
        time.sleep(0.05)
    assert not _alive(child)


def _alive(pid):
    """Tell whether pid exists and is not a zombie (/proc, independent of the launcher)."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False
