"""Packaging for pneutdc_bringup: ament_python for colcon, and a plain pip package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'pneutdc_bringup'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    python_requires='>=3.10',
    install_requires=[
        'pyyaml',
        'pneutdc_common',
        'pneutdc_plant',
        'pneutdc_controller',
        'pneutdc_actuator',
        'pneutdc_analysis',
        'tqdm',
    ],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='pneutdc developers',
    maintainer_email='maintainers@pneutdc.invalid',
    description=(
        'Bringing up the pneutdc graph: pneutdc-launch, the ROS 2 launch file, the demo, '
        'the graph parameter file, and tools that exercise a running graph (fault '
        'injection, CPU load).'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'pneutdc-launch = pneutdc_bringup.launcher:main',
            'pneutdc-demo = pneutdc_bringup.demo:main',
            'pneutdc-commission = pneutdc_bringup.commission:main',
        ],
    },
)
