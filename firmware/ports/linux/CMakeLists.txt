# ports/linux: the firmware core as a Linux process on the robot's computer, ratfw-linux
# (ports/linux/ratfw_linux.c): timerfd frames, I2C through /dev/i2c-N or a socket to device
# models, the host link on a serial device or SocketCAN, files in a state directory, optional
# SCHED_FIFO; the drivers in the board layer (ports/board). Native, or cross-compiled with
# cmake/aarch64-linux-gnu.cmake (static, so qemu-aarch64-static runs it without a sysroot).
if(NOT CMAKE_SYSTEM_NAME STREQUAL "Linux")
  message(FATAL_ERROR "ports/linux is for Linux (native, or --toolchain cmake/aarch64-linux-gnu.cmake)")
endif()
set(_cm "${CMAKE_CURRENT_SOURCE_DIR}/../cortex-m")
add_executable(ratfw_linux ratfw_linux.c linux_i2c.c linux_store.c linux_gpio.c
               "${_cm}/ratfw_port_calib.c")
set_target_properties(ratfw_linux PROPERTIES OUTPUT_NAME ratfw-linux)
target_include_directories(ratfw_linux PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}" "${_cm}")
target_compile_options(ratfw_linux PRIVATE ${RATFW_WARNINGS})
target_link_libraries(ratfw_linux PRIVATE ratboard ratfw_core)
# libgpiod (Debian libgpiod-dev, 1.x API): optional; without it no OE line, no GPIO feet
option(RATFW_LINUX_GPIOD "ports/linux: GPIO through libgpiod (if found)" ON)
set(_gpiod OFF)
if(RATFW_LINUX_GPIOD AND NOT RATFW_LINUX_STATIC)
  find_package(PkgConfig QUIET)
  if(PKG_CONFIG_FOUND)
    pkg_check_modules(GPIOD QUIET libgpiod<2)
    if(GPIOD_FOUND)
      set(_gpiod ON)
      target_compile_definitions(ratfw_linux PRIVATE RATFW_LINUX_GPIOD)
      target_include_directories(ratfw_linux PRIVATE ${GPIOD_INCLUDE_DIRS})
      target_link_libraries(ratfw_linux PRIVATE ${GPIOD_LIBRARIES})
    endif()
  endif()
endif()
message(STATUS "ports/linux: libgpiod ${_gpiod}")
if(RATFW_LINUX_STATIC)
  target_link_options(ratfw_linux PRIVATE -static)
endif()
install(TARGETS ratfw_linux RUNTIME DESTINATION bin)
install(FILES rat-fw.service DESTINATION lib/systemd/system)
