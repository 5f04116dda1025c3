"""The YAML launcher: parsing, substitutions, process output, launch's shutdown order."""

import os
import signal
import sys
import textwrap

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
    polite.write_text(textwrap.dedent("""
        import time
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
        codes = launch.shutdown(sigint_timeout=1.0, sigterm_timeout=1.0)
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
