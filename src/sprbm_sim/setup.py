from setuptools import find_packages, setup

package_name = "sprbm_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    package_data={'sprbm_sim': ['models/*.yaml', 'scenarios/*.yaml']},
    install_requires=["setuptools"],
    zip_safe=False,
    description="The SPRBM model, its recursive multibody dynamics and the closed-loop free-floating plant (ROS-free core + simulator node)",
    license="Apache-2.0",
    entry_points={"console_scripts": ['sprbm-sim = sprbm_sim.cli:main', 'simulator = sprbm_sim.ros.simulator:main']},
)
