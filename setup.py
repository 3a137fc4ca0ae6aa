"""Setuptools script of the dsmc_ros ament_python package.

`colcon build` runs this with the system setuptools; setup.cfg then puts the console scripts in
lib/dsmc_ros, where `ros2 run dsmc_ros <executable>` looks for them. ROS 2 packages (rclpy and
the message packages) are deliberately not in install_requires: on a ROS 2 machine they come
from the ROS distribution, on a pip-only machine from the pinned wheels in requirements.txt.
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = 'dsmc_ros'

setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    # The recorder hands Fast DDS this file by path, so the package is installed unzipped.
    package_data={PACKAGE_NAME + '.nodes': ['fastdds_nodes.xml', 'fastdds_udp.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        ('share/' + PACKAGE_NAME + '/config', sorted(glob('config/*.yaml'))),
        # The study files name their base params file as ../<name>.yaml, which holds here too.
        ('share/' + PACKAGE_NAME + '/config/studies', sorted(glob('config/studies/*.yaml'))),
        # The robots of docs/robot-models.md (URDF), for robot models loaded from share/.
        ('share/' + PACKAGE_NAME + '/config/robots', sorted(glob('config/robots/*.urdf'))),
        ('share/' + PACKAGE_NAME + '/config/trajectories',
         sorted(glob('config/trajectories/*.yaml'))),
        # The Foxglove layout of docs/visualisation.md.
        ('share/' + PACKAGE_NAME + '/config/foxglove', sorted(glob('config/foxglove/*.json'))),
    ],
    python_requires='>=3.10',
    install_requires=['numpy', 'matplotlib', 'pyyaml', 'rosbags'],
    zip_safe=False,
    maintainer='dsmc_ros maintainers',
    maintainer_email='dsmc_ros@example.org',
    description='Discrete sliding mode control of a two-link arm as ROS 2 nodes',
    license='Apache-2.0',
    tests_require=['pytest'],
    extras_require={'test': ['pytest', 'hypothesis']},
    entry_points={
        'console_scripts': [
            'plant_node = dsmc_ros.nodes.plant:main',
            'controller_node = dsmc_ros.nodes.controller:main',
            'recorder_node = dsmc_ros.nodes.recorder:main',
            'dsmc_sim = dsmc_ros.cli.sim:main',
            'dsmc_bringup = dsmc_ros.cli.bringup:main',
            'dsmc_param = dsmc_ros.cli.param:main',
            'dsmc_analyze = dsmc_ros.cli.analyze:main',
            'dsmc_study = dsmc_ros.cli.study:main',
            'dsmc_repair = dsmc_ros.cli.repair:main',
        ],
    },
)
