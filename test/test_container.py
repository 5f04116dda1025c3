"""
The container: the simulated vehicle runs inside the risouav image, the graph on the host.

Built by `make test-container` (docker/build_image.sh: buildah with chroot isolation on a
debootstrapped base, no registry), then run here with `buildah run --network host`, which is
what the sandbox allows (podman run cannot set rlimits here). The host's graph flies a mission
against the vehicle in the container over MAVLink on UDP, as the onboard computer flies the
autopilot on a real UAV.
"""

import json
import os
import shutil
import subprocess
import threading
import uuid

import pytest
from risouav_bridge.run.launcher import free_udp_port

from launch_testing_risouav import stop_process_group

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
IMAGE = os.environ.get('RISOUAV_IMAGE', 'risouav:latest')

pytestmark = [
    pytest.mark.container,
    pytest.mark.skipif(os.environ.get('RISOUAV_CONTAINER_TESTS') != '1',
                       reason='container tests run with `make test-container`'),
]


@pytest.fixture
def container():
    assert shutil.which('buildah'), 'buildah missing: run docker/build_image.sh first'
    name = f'risouav-test-{uuid.uuid4().hex[:8]}'
    subprocess.run(['buildah', 'from', '--pull=never', '--name', name, IMAGE], check=True,
                   capture_output=True)
    yield name
    subprocess.run(['buildah', 'rm', name], capture_output=True)


def test_graph_on_host_flies_the_vehicle_in_the_container(container, tmp_path, ros_domain):
    port = free_udp_port()
    sim = subprocess.Popen(
        ['buildah', 'run', '--isolation', 'chroot', '--network', 'host', container, '--',
         '/opt/risouav/docker/entrypoint.sh', 'risouav_sim', '--connection',
         f'udpout:127.0.0.1:{port}', '--scenario', '/opt/risouav/maps/dense_urban'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    sim_lines = []
    reader = threading.Thread(target=lambda: sim_lines.extend(sim.stdout), daemon=True)
    reader.start()
    out = tmp_path / 'mission'
    try:
        mission = subprocess.run(
            ['risouav', 'mission', os.path.join(ROOT, 'maps', 'dense_urban'),
             '--external-vehicle', '--mavlink-port', str(port), '--out', str(out)],
            capture_output=True, text=True, timeout=600)
    finally:
        stop_process_group(sim)
        reader.join(5)
    sim_output = ''.join(sim_lines)
    assert 'risouav_sim ready' in sim_output, sim_output[-3000:]
    assert mission.returncode == 0, mission.stdout[-3000:] + mission.stderr[-3000:]
    report = json.loads((out / 'mission.json').read_text())
    assert report['completed']
    assert report['slots_flown'] >= 190
    assert 'risouav_sim' not in report['exit_codes']      # the vehicle was the container's
    # the container's vehicle obeyed the host's graph: offboard, armed, flew, landed
    for event in ('OFFBOARD: commanded', 'Armed by external command', 'Landing detected'):
        assert event in sim_output, sim_output[-3000:]
