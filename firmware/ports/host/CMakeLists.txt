# ports/host: the core as a shared library for the host (ctypes: rat_hil/native/).
# The library lands in <build>/lib/libratfw.so.
add_library(ratfw SHARED $<TARGET_OBJECTS:ratfw_objects> $<TARGET_OBJECTS:ratfw_link_objects>
            ratfw_host.c ratfw_host_batch.c)
target_include_directories(ratfw PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}")
target_compile_options(ratfw PRIVATE ${RATFW_WARNINGS})
target_link_libraries(ratfw PUBLIC ratfw_objects m)
set_target_properties(ratfw PROPERTIES LIBRARY_OUTPUT_DIRECTORY "${PROJECT_BINARY_DIR}/lib")
if(NOT RATFW_PYTHON_PACKAGE) # a wheel holds one file, not a chain of soname symlinks
  set_target_properties(ratfw PROPERTIES VERSION ${PROJECT_VERSION}
                        SOVERSION ${PROJECT_VERSION_MAJOR})
endif()
