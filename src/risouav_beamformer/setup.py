"""Package set-up for risouav_beamformer (ament_python)."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'risouav_beamformer'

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
        'RISoUAV passive beamforming: RIS phase shifts, eq. (17), and the achieved link '
        'quality (core and node).'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'beamformer = risouav_beamformer.beamformer_node:main',
        ],
    },
)
