# Interface include dirs that CMake refuses, dropped from targets' INTERFACE_INCLUDE_DIRECTORIES.
# Generator expressions (rosidl's generated include dirs) are always kept.
#
# 1. The ros-jazzy-* wheels export targets whose interface names the wheel build host's CPython and
#    numpy include dirs ("includes non-existent path"): dropped from every imported target once all
#    find_package() calls are done.
# 2. When the venv lives inside the source tree (./.venv), rosidl_generator_py's PUBLIC numpy
#    include dir lies under the source dir, which CMake forbids in an exported target's interface.
#    Consumers of the exported target need no numpy headers: kept for compiling, dropped from the
#    interface (ctcr_drop_source_prefixed_interface_dirs).

# Keep only the entries of ${target}'s interface include dirs that pass the check:
# MODE EXISTING keeps existing paths, MODE OUTSIDE_SOURCE keeps paths outside CMAKE_SOURCE_DIR.
function(ctcr_filter_interface_include_dirs target mode)
  get_target_property(include_dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT include_dirs)
    return()
  endif()
  set(kept "")
  foreach(dir IN LISTS include_dirs)
    if(mode STREQUAL "EXISTING")
      set(keep FALSE)
      if(EXISTS "${dir}")
        set(keep TRUE)
      endif()
    else()
      cmake_path(IS_PREFIX CMAKE_SOURCE_DIR "${dir}" NORMALIZE under_source)
      set(keep TRUE)
      if(under_source)
        set(keep FALSE)
      endif()
    endif()
    if(dir MATCHES "^\\$<" OR keep)
      list(APPEND kept "${dir}")
    endif()
  endforeach()
  set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${kept}")
endfunction()

function(ctcr_drop_missing_include_dirs)
  get_directory_property(imported_targets DIRECTORY "${CMAKE_SOURCE_DIR}" IMPORTED_TARGETS)
  foreach(target IN LISTS imported_targets)
    ctcr_filter_interface_include_dirs(${target} EXISTING)
  endforeach()
endfunction()

function(ctcr_drop_source_prefixed_interface_dirs target)
  ctcr_filter_interface_include_dirs(${target} OUTSIDE_SOURCE)
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL ctcr_drop_missing_include_dirs)
