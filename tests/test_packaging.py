"""Each ROS package's package.xml declares what its Python code imports (exec_depend), no more and
no less: a colcon workspace resolved by rosdep then has everything the nodes import."""
import ast
import glob
import os
import sys
import xml.etree.ElementTree as ET

import pytest

TOP = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# an imported module -> its rosdep key (ROS packages: their own name; Python libraries: rosdep's
# python3-<name> where a system package exists, python3-<name>-pip, rosdep's convention, where not)
KEYS = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml", "matplotlib": "python3-matplotlib",
        "PIL": "python3-pil", "numba": "python3-numba", "llvmlite": "python3-numba", "tqdm": "python3-tqdm",
        "rosbags": "python3-rosbags-pip", "mcap": "python3-mcap-pip", "distributed": "python3-distributed-pip",
        "pyarrow": "python3-pyarrow-pip", "optuna": "python3-optuna-pip"}
ROS = {"rclpy", "builtin_interfaces", "diagnostic_msgs", "geometry_msgs", "nav_msgs", "rcl_interfaces", "rosgraph_msgs",
       "sensor_msgs", "std_msgs", "tf2_msgs", "visualization_msgs", "sprbm_interfaces", "sprbm_sim", "sprbm_control"}


def imported(pkg):
    """The rosdep keys of every module the package's code imports (top level, not the stdlib)."""
    keys = set()
    for path in glob.glob(os.path.join(TOP, "src", pkg, pkg, "**", "*.py"), recursive=True):
        for node in ast.walk(ast.parse(open(path).read())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for top in {n.split(".")[0] for n in names} - set(sys.stdlib_module_names) - {pkg}:
                assert top in ROS or top in KEYS, f"{os.path.relpath(path, TOP)} imports {top}: add its rosdep key to KEYS"
                keys.add(top if top in ROS else KEYS[top])
    return keys


@pytest.mark.parametrize("pkg", ["sprbm_sim", "sprbm_control", "sprbm_bringup"])
def test_package_xml_declares_what_the_code_imports(pkg):
    root = ET.parse(os.path.join(TOP, "src", pkg, "package.xml")).getroot()
    declared = {e.text for e in root if e.tag in ("exec_depend", "depend")}
    code = imported(pkg)
    assert not code - declared, f"{pkg}/package.xml lacks {sorted(code - declared)}"
    assert not declared - code, f"{pkg}/package.xml declares {sorted(declared - code)}, which nothing imports"
