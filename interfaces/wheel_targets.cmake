# The ROS 2 message wheels on PyPI export their Python C-extension targets with the include
# directories of the machine that built them (/opt/python/...), which do not exist here. Point
# every imported *__rosidl_generator_py target found so far at this interpreter's headers and
# numpy's, so that rosidl_generate_interfaces can link against the installed message packages.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
get_directory_property(_actsync_imported IMPORTED_TARGETS)
foreach(_target IN LISTS _actsync_imported)
  if(_target MATCHES "__rosidl_generator_py$")
    set_target_properties(${_target} PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()
