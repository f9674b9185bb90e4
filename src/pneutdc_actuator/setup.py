"""Packaging for pneutdc_actuator: ament_python for colcon, and a plain pip package."""

from setuptools import find_packages, setup

package_name = 'pneutdc_actuator'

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
        'pneutdc_common',
    ],
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='pneutdc developers',
    maintainer_email='maintainers@pneutdc.invalid',
    description=(
        'Pressure-actuator compensator: inverse valve model feedforward plus PD feedback '
        'driving a proportional pneumatic valve, with its safety supervisor.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'actuator_compensator = pneutdc_actuator.compensator_node:main',
            'valve_excitation = pneutdc_actuator.excitation_node:main',
        ],
    },
)
