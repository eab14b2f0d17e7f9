# The ros-jazzy-* wheels export targets whose INTERFACE_INCLUDE_DIRECTORIES name the wheel build
# host's CPython and numpy include dirs. CMake refuses imported targets with non-existent include
# paths ("includes non-existent path"), so drop those entries from every imported target once all
# find_package() calls are done. Generator expressions are kept as they are.
function(ctcr_drop_missing_include_dirs)
  get_directory_property(imported_targets DIRECTORY "${CMAKE_SOURCE_DIR}" IMPORTED_TARGETS)
  foreach(target IN LISTS imported_targets)
    get_target_property(include_dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT include_dirs)
      continue()
    endif()
    set(kept "")
    foreach(dir IN LISTS include_dirs)
      if(dir MATCHES "^\\$<" OR EXISTS "${dir}")
        list(APPEND kept "${dir}")
      endif()
    endforeach()
    set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${kept}")
  endforeach()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL ctcr_drop_missing_include_dirs)

# When the venv lives inside the source tree (./.venv), rosidl_generator_py's PUBLIC numpy include
# dir lies under the source dir, which CMake forbids in an exported target's interface. Consumers
# of the exported target do not need numpy headers: keep them for compiling, drop them from the
# interface. Generator expressions (the generated include dirs) are kept.
function(ctcr_drop_source_prefixed_interface_dirs target)
  get_target_property(include_dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT include_dirs)
    return()
  endif()
  set(kept "")
  foreach(dir IN LISTS include_dirs)
    cmake_path(IS_PREFIX CMAKE_SOURCE_DIR "${dir}" NORMALIZE under_source)
    if(dir MATCHES "^\\$<" OR NOT under_source)
      list(APPEND kept "${dir}")
    endif()
  endforeach()
  set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${kept}")
endfunction()
