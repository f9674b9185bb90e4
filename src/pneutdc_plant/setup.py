"""Packaging for pneutdc_plant: ament_python for colcon, and a plain pip package."""

from setuptools import find_packages, setup

package_name = 'pneutdc_plant'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    python_requires='>=3.10',
    install_requires=[
        'numpy',
        'scipy',
        'pyyaml',
        'pneutdc_common',
    ],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='pneutdc developers',
    maintainer_email='maintainers@pneutdc.invalid',
    description=(
        'The plant side of the loop: the single-chamber pneumatic isolator of Shin & Kim '
        '(2009) as a simulated plant (plant_sim), its sensors and ground motion, and the '
        'rig side: the sensor bridge to a real DAQ and a fake DAQ.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_sim = pneutdc_plant.plant_sim_node:main',
            'sensor_bridge = pneutdc_plant.sensor_bridge_node:main',
            'fake_daq = pneutdc_plant.fake_daq:main',
        ],
    },
)
