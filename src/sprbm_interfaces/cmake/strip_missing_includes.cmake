# Passed with -DCMAKE_PROJECT_INCLUDE= when building against the PyPI ROS 2 wheels only (see
# docs/node-graph.md, "ROS 2 on PyPI"): their exported *__rosidl_generator_py targets list include folders
# of the machine that built the wheels, and CMake stops at generate time. At the end of the
# configure step, drop the folders that do not exist. A normal Jazzy install never needs this.
function(_sprbm_strip_missing_includes)
  get_property(targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(t IN LISTS targets)
    get_target_property(dirs ${t} INTERFACE_INCLUDE_DIRECTORIES)
    if(dirs)
      set(keep "")
      foreach(d IN LISTS dirs)
        if(d MATCHES "\\$<" OR EXISTS "${d}")
          list(APPEND keep "${d}")
        endif()
      endforeach()
      set_target_properties(${t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${keep}")
    endif()
  endforeach()
endfunction()
cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _sprbm_strip_missing_includes)
