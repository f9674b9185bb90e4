"""Packaging for pneutdc_common: ament_python for colcon, and a plain pip package."""

from setuptools import find_packages, setup

package_name = 'pneutdc_common'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['ros/*.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    python_requires='>=3.10',
    install_requires=[
        'numpy',
        'scipy',
        'pyyaml',
    ],
    extras_require={'test': ['pytest', 'hypothesis']},
    zip_safe=True,
    maintainer='pneutdc developers',
    maintainer_email='maintainers@pneutdc.invalid',
    description=(
        'Foundation of pneutdc: errors, validation, parameter declarations, topic names, '
        'stamp pairing, watchdogs and safety latches, CDR codecs, discrete filters, '
        'sensor calibrations and the ROS 2 node plumbing every node shares.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [],
    },
)
