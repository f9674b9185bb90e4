"""Packaging for pneutdc_controller: ament_python for colcon, and a plain pip package."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'pneutdc_controller'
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
    install_requires=['numpy', 'scipy', 'pyyaml', 'pneutdc_plant'],
    zip_safe=True,
    maintainer='pneutdc developers',
    maintainer_email='maintainers@pneutdc.invalid',
    description=(
        'State estimator (40 Hz Butterworth + modified integration) and time delay '
        'controller (TDC) for active pneumatic vibration isolation.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'state_estimator = pneutdc_controller.state_estimator_node:main',
            'tdc_controller = pneutdc_controller.tdc_controller_node:main',
        ],
    },
)
