import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'pollinate'
here = os.path.dirname(os.path.abspath(__file__))


def _files(folder, pattern):
    """Files of ``folder`` (installed to share/pollinate/<folder>, as colcon does)."""
    return sorted(os.path.relpath(p, here) for p in glob(os.path.join(here, folder, pattern)))


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'tests']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', _files('launch', '*.launch.py')),
        ('share/' + package_name + '/rviz', _files('rviz', '*.rviz')),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='Swarm pollination project',
    maintainer_email='dev@example.com',
    description='The pollinate CLI, the in-process closed loop and micro-model validation (offline composition)',
    license='MIT',
    entry_points={
        'console_scripts': [
            'pollinate = pollinate.cli:main',
        ],
    },
)
