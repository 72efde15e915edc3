# ports/cortex-m: the whole core (+ the on-board policy with RATFW_WITH_POLICY) as a
# Cortex-M4F image, ratfw_cm4.elf, with the minimal port (main.c, startup.c, board_stub.c,
# cortex_m4.ld; ratfw_port_calib.c: the calibration record in flash).  The host links in the
# image are RATFW_LINKS (firmware/CMakeLists.txt: "mavlink;can", mavlink or can).  Build with
# the toolchain file (cmake/arm-none-eabi.cmake) or the `cortex-m4` preset;
# `python -m rat_hil.bench.firmware_footprint` reports flash and RAM.
if(NOT CMAKE_C_COMPILER_ID STREQUAL "GNU" OR NOT CMAKE_CROSSCOMPILING)
  message(FATAL_ERROR "ports/cortex-m needs arm-none-eabi-gcc: configure with "
          "--toolchain firmware/cmake/arm-none-eabi.cmake (or the cortex-m4 preset)")
endif()
add_executable(ratfw_cm4 main.c startup.c board_stub.c ratfw_port_calib.c)
set_target_properties(ratfw_cm4 PROPERTIES SUFFIX ".elf")
target_include_directories(ratfw_cm4 PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
target_compile_options(ratfw_cm4 PRIVATE ${RATFW_WARNINGS})
if(RATFW_STACK_USAGE)
  target_compile_options(ratfw_cm4 PRIVATE -fstack-usage -fcallgraph-info=su)
endif()
target_link_libraries(ratfw_cm4 PRIVATE ratfw_core)
set(_ld "${CMAKE_CURRENT_SOURCE_DIR}/cortex_m4.ld")
target_link_options(ratfw_cm4 PRIVATE "-T${_ld}"
                    "-Wl,-Map=$<TARGET_FILE_DIR:ratfw_cm4>/ratfw_cm4.map" -Wl,--print-memory-usage)
set_target_properties(ratfw_cm4 PROPERTIES LINK_DEPENDS "${_ld}")

# The same port with the real drivers behind the board hooks (board_drivers.c over
# ports/board: PCA9685, MPU-6050, ADS1115), ratfw_cm4_drivers.elf; the I2C peripheral is the
# board's (board_i2c_xfer, weak default: nothing answers). Sized by rat_hil.bench.board.
add_executable(ratfw_cm4_drivers main.c startup.c board_stub.c board_drivers.c
               ratfw_port_calib.c)
set_target_properties(ratfw_cm4_drivers PROPERTIES SUFFIX ".elf")
target_include_directories(ratfw_cm4_drivers PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
target_compile_options(ratfw_cm4_drivers PRIVATE ${RATFW_WARNINGS})
target_link_libraries(ratfw_cm4_drivers PRIVATE ratboard ratfw_core)
target_link_options(ratfw_cm4_drivers PRIVATE "-T${_ld}"
                    "-Wl,-Map=$<TARGET_FILE_DIR:ratfw_cm4_drivers>/ratfw_cm4_drivers.map")
set_target_properties(ratfw_cm4_drivers PROPERTIES LINK_DEPENDS "${_ld}")
