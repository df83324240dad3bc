# Sourced by the build scripts: the ROS 2 wheels' own environment for cmake and the rosidl
# generators (PATH, AMENT_PREFIX_PATH, PYTHONPATH, LD_LIBRARY_PATH), for the venv at $venv.
py="$venv/bin/python"
export PATH="$venv/bin:$PATH"
export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export PYTHONPATH="$("$py" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
export LD_LIBRARY_PATH="$venv/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
# the wheels' exported CMake targets name include folders of the machine that built them
strip_includes="$top/src/sprbm_interfaces/cmake/strip_missing_includes.cmake"
