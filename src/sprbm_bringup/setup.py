from setuptools import find_packages, setup

package_name = "sprbm_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # the launch-free start of the graph, where ros2 run looks for a package's executables
        ("lib/" + package_name, ["scripts/start_graph.sh"]),
        # the graph's parameter file, an RViz config and a Foxglove layout of the robot's standard topics
        ("share/" + package_name + "/config", ["config/sprbm.rviz", "config/sprbm.foxglove.json", "config/sprbm.yaml"]),
    ],
    
    install_requires=["setuptools"],
    zip_safe=False,
    description="Experiments, reports, recording and launch-free start of the SPRBM graph",
    license="Apache-2.0",
    entry_points={"console_scripts": ['sprbm-experiment = sprbm_bringup.experiment:main', 'sprbm-bag-report = sprbm_bringup.bag_report:main', 'sprbm-bag-recover = sprbm_bringup.bag_recover:main', 'recorder = sprbm_bringup.recorder:main', 'sprbm-graph-composed = sprbm_bringup.composed:main']},
)
