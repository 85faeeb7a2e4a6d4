import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'hive_supervisor'
here = os.path.dirname(os.path.abspath(__file__))


def _config_files():
    """YAML parameter files under config/ (installed to share/<pkg>/config)."""
    return sorted(os.path.relpath(p, here)
                  for p in glob(os.path.join(here, 'config', '*.yaml')))


data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
]
if _config_files():
    data_files.append(('share/' + package_name + '/config', _config_files()))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'tests']),
    package_data={
        package_name: ['data/params/*.yaml'],
    },
    data_files=data_files,
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='Swarm pollination project',
    maintainer_email='dev@example.com',
    description='Hive of the robotic-bee swarm: macro model, metrics, optimisers, strategies, the experiment engine and hive_supervisor_node',
    license='MIT',
    entry_points={
        'console_scripts': [
            'hive_supervisor_node = hive_supervisor.node:main',
        ],
    },
)
