"""ament_python build of arm2r: console scripts go to lib/arm2r (see setup.cfg) for `ros2 run`."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'arm2r'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'README.md']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/bags', glob('bags/*.mcap') + glob('bags/*.md')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
        ('share/' + package_name + '/urdf', glob('urdf/*.urdf')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='arm2r maintainers',
    maintainer_email='arm2r@example.com',
    description='Planar 2R arm: kinematics, dynamics, ROS 2 nodes and MCAP bag tools.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'dynamics_node = arm2r.ros.dynamics_node:main',
            'kinematics_node = arm2r.ros.kinematics_node:main',
            'torque_controller_node = arm2r.ros.torque_controller_node:main',
            'bringup = arm2r.ros.bringup:main',
            'bag = arm2r.optional:bag_main',
            'demo = arm2r.optional:demo_main',
        ],
    },
)
