from setuptools import find_packages, setup

package_name = 'hev_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='HEV two-PG DP team',
    maintainer_email='hev-dev@example.org',
    description='Bring-up of the HEV node graph (the launcher behind launch_scripts/run_graph.py)',
    license='Apache-2.0',
    entry_points={'console_scripts': []},
)
