from setuptools import find_packages, setup

package_name = 'pollinate'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'tests']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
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
