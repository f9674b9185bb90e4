"""Packaging for pneutdc_actuator: ament_python for colcon, and a plain pip package."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'pneutdc_actuator'
# The parameter files live once, in the repository's top-level config/ directory.
config_dir = os.path.join('..', '..', 'config')
config_files = sorted(glob(os.path.join(config_dir, '*.yaml')))
if not config_files:
    # Without this check a copy of src/ alone builds without share/<pkg>/config, silently.
    raise SystemExit(
        f'{package_name}: no parameter files in {os.path.abspath(config_dir)}: build from a '
        'checkout of the whole pneutdc repository (config/ sits beside src/)'
    )

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', config_files),
    ],
    python_requires='>=3.10',
    install_requires=['numpy', 'scipy', 'pyyaml', 'pneutdc_plant', 'pneutdc_controller'],
    zip_safe=True,
    maintainer='pneutdc developers',
    maintainer_email='maintainers@pneutdc.invalid',
    description=(
        'Pressure-actuator compensator: inverse valve model feedforward plus PD feedback '
        'driving a proportional pneumatic valve.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'actuator_compensator = pneutdc_actuator.compensator_node:main',
        ],
    },
)
