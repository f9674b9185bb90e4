"""Packaging for pneutdc_controller: ament_python for colcon, and a plain pip package."""

from setuptools import find_packages, setup

package_name = 'pneutdc_controller'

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
        'State estimator (40 Hz Butterworth + modified integration) and time delay '
        'controller (TDC) for active pneumatic vibration isolation.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'state_estimator = pneutdc_controller.state_estimator_node:main',
            'tdc_controller = pneutdc_controller.tdc_controller_node:main',
            'table_controller = pneutdc_controller.table_controller_node:main',
        ],
    },
)
