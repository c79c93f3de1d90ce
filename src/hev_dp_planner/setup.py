from setuptools import find_packages, setup

package_name = 'hev_dp_planner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'matplotlib', 'PyYAML', 'dask',
                      'distributed', 'pyarrow'],
    extras_require={'test': ['pytest', 'hypothesis']},
    zip_safe=False,
    maintainer='HEV two-PG DP team',
    maintainer_email='hev-dev@example.org',
    description='Dynamic-programming energy manager for the two-planetary-gear HEV',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'hev-dp = hev_dp_planner.cli:main',
            'hev-sweep = hev_dp_planner.studies.sweep:main',
            'planner = hev_dp_planner.control.planner_node:main',
            'ecms = hev_dp_planner.control.ecms_node:main',
        ],
    },
)
