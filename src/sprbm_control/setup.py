from setuptools import find_packages, setup

package_name = "sprbm_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    
    install_requires=["setuptools"],
    zip_safe=False,
    description="Controllers of the paper's Sections IV-V: bus law, RFT, CFT, DFT, RPD, allocation (ROS-free core + controller nodes)",
    license="Apache-2.0",
    entry_points={"console_scripts": ['joint_controller = sprbm_control.ros.nodes:joint_controller_main', 'bus_controller = sprbm_control.ros.nodes:bus_controller_main', 'allocator = sprbm_control.ros.nodes:allocator_main', 'centralized_controller = sprbm_control.ros.nodes:centralized_controller_main']},
)
