"""Package set-up for risouav_bridge (ament_python)."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'risouav_bridge'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', glob('launch/*.yaml')),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='RISoUAV team',
    maintainer_email='team@risouav.dev',
    description=(
        'RISoUAV MAVLink bridge, simulated PX4-style vehicle, MCAP recorder, replay, '
        'launcher and the risouav command.'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'mavlink_bridge = risouav_bridge.mavlink.bridge_node:main',
            'risouav_sim = risouav_bridge.sim.main:main',
            'risouav = risouav_bridge.cli.main:main',
            'risouav_fault_proxy = risouav_bridge.run.fault_proxy:main',
            'mcap_recorder = risouav_bridge.log.recorder_node:main',
            'mission_executive = risouav_bridge.mission.executive_node:main',
            'scene_publisher = risouav_bridge.viz.scene_node:main',
            'lifecycle_manager = risouav_bridge.run.lifecycle_manager_node:main',
        ],
    },
)
