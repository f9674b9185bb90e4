"""Packaging for pneutdc_analysis: ament_python for colcon, and a plain pip package."""

from setuptools import find_packages, setup

package_name = 'pneutdc_analysis'

setup(
    name=package_name,
    version='0.2.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['data/*.csv']},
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
        'pneutdc_plant',
        'pneutdc_controller',
        'pneutdc_actuator',
        'matplotlib',
        'rosbags>=0.11,<0.12',
        'ruamel.yaml',
        'tqdm',
    ],
    extras_require={'test': ['pytest', 'hypothesis']},
    zip_safe=True,
    maintainer='pneutdc developers',
    maintainer_email='maintainers@pneutdc.invalid',
    description=(
        'Offline closed-loop simulator, stability analysis, transmissibility and '
        'vibration-criterion analysis from rosbag2 bags, the recorder and its bag I/O.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'pneutdc-sim = pneutdc_analysis.sim_cli:main',
            'pneutdc-transmissibility = pneutdc_analysis.transmissibility:cli',
            'pneutdc-identify = pneutdc_analysis.identify:cli',
            'identify = pneutdc_analysis.identify:main',
            'recorder = pneutdc_analysis.recorder_node:main',
            'transmissibility = pneutdc_analysis.transmissibility:main',
        ],
    },
)
