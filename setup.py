"""ament_python package pam_control: builds with colcon (ROS 2 Jazzy) and installs with pip."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'pam_control'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    package_data={package_name: ['scenarios/*.yaml', 'scenarios/params/*.yaml', 'py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    python_requires='>=3.10',
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml', 'matplotlib', 'rosbags>=0.10',
                      'tqdm', 'pyserial'],
    extras_require={
        'test': ['pytest', 'pytest-xdist', 'hypothesis', 'ruff', 'mcap', 'mcap-ros2-support',
                 'scipy', 'colcon-common-extensions', 'dask', 'distributed', 'rosdep'],
        'bench': ['scipy', 'dask', 'distributed'],
        'dask': ['dask', 'distributed'],
        # the compiled path of the offline simulator (pam_control.core.sim.compiled)
        'fast': ['numba'],
    },
    zip_safe=False,
    maintainer='pam_control developers',
    maintainer_email='pam_control@example.invalid',
    description='Adaptive backstepping control of a pneumatic-muscle joint with input '
                'saturation: ROS 2 nodes, offline simulator, bag tools.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'pam-sim = pam_control.cli.sim:main',
            'pam-reproduce = pam_control.cli.reproduce:main',
            'plant_sim = pam_control.nodes.plant_sim:main',
            'adaptive_controller = pam_control.nodes.adaptive_controller:main',
            'reference = pam_control.nodes.reference:main',
            'recorder = pam_control.nodes.recorder:main',
            'replay = pam_control.nodes.replay:main',
            'pam-run = pam_control.cli.run:main',
            'pam-report = pam_control.cli.report:main',
            'pam-montecarlo = pam_control.cli.montecarlo:main',
            'loop = pam_control.nodes.loop:main',
            'excitation = pam_control.nodes.excitation:main',
            'pam-identify = pam_control.cli.identify:main',
            'valve_driver = pam_control.nodes.valve_driver:main',
            'pam-fake-device = pam_control.cli.fake_device:main',
            'pam-check-driver = pam_control.cli.check_driver:main',
            'pam-tune = pam_control.cli.tune:main',
        ],
    },
)
