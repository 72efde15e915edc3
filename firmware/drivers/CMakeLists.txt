# firmware/drivers: the robot's device drivers (PCA9685, MPU-6050, ADS1x15, GPIO feet, the
# board) behind one I2C ops table; built from firmware/CMakeLists.txt with the core's flags.
# Not linked into the core yet: a port (or ports/host's tests) links ratdrv.
set(RATDRV_SOURCES
    src/ratdrv_i2c.c
    src/ratdrv_pca9685.c
    src/ratdrv_mpu6050.c
    src/ratdrv_ads1x15.c
    src/ratdrv_gpio_feet.c
    src/ratdrv_board.c)

add_library(ratdrv_objects OBJECT ${RATDRV_SOURCES})
target_include_directories(ratdrv_objects PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}/include")
target_compile_options(ratdrv_objects PRIVATE ${RATFW_WARNINGS})
target_compile_options(ratdrv_objects PUBLIC ${RATFW_FP_FLAGS} ${RATFW_SAN_FLAGS})
target_link_options(ratdrv_objects PUBLIC ${RATFW_SAN_FLAGS})
if(RATFW_STACK_USAGE)
  target_compile_options(ratdrv_objects PRIVATE -fstack-usage -fcallgraph-info=su)
endif()
if(NOT CMAKE_CROSSCOMPILING)
  set_target_properties(ratdrv_objects PROPERTIES POSITION_INDEPENDENT_CODE ON)
endif()
add_library(ratdrv STATIC $<TARGET_OBJECTS:ratdrv_objects>)
target_link_libraries(ratdrv PUBLIC ratdrv_objects)

# libratdrv.so for ctypes: the drivers against the Python device models
# (rat_hil/devices/driver_lib.py); lands in <build>/lib/.
if(RATFW_BUILD_HOST AND NOT CMAKE_CROSSCOMPILING)
  # with the board layer (ports/board: `rat-hil sitl --devices`, rat_hil/sim/sitl/devices.py)
  add_library(ratdrv_host SHARED $<TARGET_OBJECTS:ratdrv_objects>
              $<TARGET_OBJECTS:ratboard_objects> host/ratdrv_host.c)
  target_link_libraries(ratdrv_host PUBLIC ratdrv_objects ratboard_objects)
  target_compile_options(ratdrv_host PRIVATE ${RATFW_WARNINGS})
  set_target_properties(ratdrv_host PROPERTIES OUTPUT_NAME ratdrv
                        LIBRARY_OUTPUT_DIRECTORY "${PROJECT_BINARY_DIR}/lib")
endif()

if(RATFW_BUILD_TESTS)
  add_executable(test_drivers tests/test_drivers.c tests/fake_chips.c)
  target_link_libraries(test_drivers PRIVATE ratdrv m)
  target_compile_options(test_drivers PRIVATE -Wall -Wextra -Werror -pedantic)
  add_test(NAME test_drivers COMMAND test_drivers)
endif()
