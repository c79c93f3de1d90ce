from glob import glob

from setuptools import find_packages, setup

package_name = 'hev_sim_node'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['py.typed'],
                  package_name + '.model': ['data/*.yaml', 'data/*.json']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob(package_name + '/model/data/*.yaml')
         + glob(package_name + '/model/data/*.json')),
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
            'demo = hev_sim_node.model.demo:main',
            'plant = hev_sim_node.plant.plant_node:main',
            'fit_component_maps = hev_sim_node.model.fitting:main',
            'recorder = hev_sim_node.bag.recorder_node:main',
            'replay = hev_sim_node.bag.replay_node:main',
            'hev-compare = hev_sim_node.analysis.compare:main',
        ],
    },
)
