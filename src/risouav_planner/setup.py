"""Package set-up for risouav_planner (ament_python)."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'risouav_planner'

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
        'RISoUAV scenarios, LoS world, channel, energy, Stage 1 tube planner and Stage 2 '
        'receding horizon (core and nodes).'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'route_listener = risouav_planner.route_listener_node:main',
            'ambulance = risouav_planner.ambulance_node:main',
            'tube_planner = risouav_planner.tube_planner_node:main',
            'receding_horizon = risouav_planner.receding_horizon_node:main',
        ],
    },
)
