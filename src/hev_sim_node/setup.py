from glob import glob

from setuptools import find_packages, setup

package_name = 'hev_sim_node'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['data/*.yaml', 'data/*.json', 'py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob(package_name + '/data/*.yaml')
         + glob(package_name + '/data/*.json')),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'PyYAML', 'matplotlib'],
    extras_require={'test': ['pytest', 'hypothesis']},
    zip_safe=False,
    maintainer='HEV two-PG DP team',
    maintainer_email='hev-dev@example.org',
    description='Exact two-planetary-gear HEV model and plant node',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'demo = hev_sim_node.demo:main',
            'plant = hev_sim_node.plant_node:main',
            'fit_component_maps = hev_sim_node.fitting:main',
            'recorder = hev_sim_node.recorder_node:main',
            'replay = hev_sim_node.replay_node:main',
            'hev-compare = hev_sim_node.compare:main',
        ],
    },
)
