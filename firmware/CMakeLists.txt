# rat-hil firmware: pure C99 core + ports.  See firmware/README.md.
cmake_minimum_required(VERSION 3.20)
project(ratfw VERSION 0.1.0 DESCRIPTION "rat robot firmware core" LANGUAGES C)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(RATFW_BUILD_TESTS "Build the C unit tests and the fuzz driver (ctest)" ON)
option(RATFW_BUILD_HOST "Build ports/host (libratfw shared library)" ON)
option(RATFW_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(RATFW_LIBFUZZER "Build the libFuzzer target (needs clang)" OFF)
option(RATFW_BUILD_CORTEX_M "Build ports/cortex-m (needs the arm-none-eabi toolchain file)" OFF)
option(RATFW_BUILD_TOOLS "Build the host tools (golden-vector generator)" ON)
# The Python package build (scikit-build-core, pyproject.toml) sets this: libratfw and the
# firmware sources are installed into rat_hil/_native of the wheel.
option(RATFW_PYTHON_PACKAGE "Install libratfw and the sources into the Python package" OFF)
option(RATFW_BUILD_QEMU "Build ports/qemu-netduinoplus2, the HITL image (arm-none-eabi)" OFF)
# ports/linux, the firmware as a Linux process (native, or cmake/aarch64-linux-gnu.cmake)
option(RATFW_BUILD_LINUX "Build ports/linux (ratfw-linux)" OFF)
option(RATFW_LINUX_STATIC "ports/linux: a static executable" OFF)
# Stack usage and call graphs of the core (.su/.ci next to the objects) for the footprint
# report (rat_hil/bench/firmware_footprint.py); GCC only.
option(RATFW_STACK_USAGE "Compile with -fstack-usage -fcallgraph-info=su" OFF)
set(RATFW_FUZZ_ITERATIONS "20000" CACHE STRING "Inputs of the seeded fuzz driver in ctest")
# On-board policy (autonomous mode): the C that `rat-hil export ... --c DIR` generates, built
# into the core with firmware/policy/ratfw_autonomous.c.  RATFW_POLICY_DIR (or
# RATFW_POLICY_ONNX) is read by policy/CMakeLists.txt.
option(RATFW_WITH_POLICY "Build an on-board policy into the core (RATFW_POLICY_DIR)" OFF)
# Host links built into the core library: "mavlink;can" (the default; the tests, ports/host
# and the Python package need both), or one of them for a single-link MCU image (ports/cortex-m:
# the other link's ~8-11 kB of flash stay out; board_link_can then does not exist).
set(RATFW_LINKS "mavlink;can" CACHE STRING "Host links in the core library: mavlink, can or both")
set(_ratfw_known_links mavlink can)
if(NOT RATFW_LINKS)
  message(FATAL_ERROR "RATFW_LINKS is empty: give mavlink, can or \"mavlink;can\"")
endif()
foreach(_l IN LISTS RATFW_LINKS)
  if(NOT _l IN_LIST _ratfw_known_links)
    message(FATAL_ERROR "RATFW_LINKS: unknown link '${_l}' (mavlink, can)")
  endif()
endforeach()
set(RATFW_LINK_MAVLINK 0)
set(RATFW_LINK_CAN 0)
if("mavlink" IN_LIST RATFW_LINKS)
  set(RATFW_LINK_MAVLINK 1)
endif()
if("can" IN_LIST RATFW_LINKS)
  set(RATFW_LINK_CAN 1)
endif()
if(NOT (RATFW_LINK_MAVLINK AND RATFW_LINK_CAN))
  foreach(_o RATFW_BUILD_TESTS RATFW_BUILD_HOST RATFW_PYTHON_PACKAGE)
    if(${_o})
      message(FATAL_ERROR "RATFW_LINKS=${RATFW_LINKS}: ${_o} needs both links (the default "
              "\"mavlink;can\"); a single-link build is for an MCU image: -D${_o}=OFF")
    endif()
  endforeach()
endif()
if(RATFW_BUILD_QEMU AND NOT RATFW_LINK_MAVLINK)
  message(FATAL_ERROR "ports/qemu-netduinoplus2 (HITL) talks MAVLink: RATFW_LINKS needs mavlink")
endif()

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Debug CACHE STRING "Build type" FORCE)
endif()

# Warnings are errors everywhere; no FMA contraction so that the filter's float32 results
# equal the Python reference bit for bit.
set(RATFW_WARNINGS -Wall -Wextra -Werror -pedantic -Wshadow -Wconversion -Wno-sign-conversion
    -Wstrict-prototypes -Wmissing-prototypes -Wundef -Wdouble-promotion)
set(RATFW_FP_FLAGS -ffp-contract=off -fno-fast-math)
if(RATFW_SANITIZE)
  set(RATFW_SAN_FLAGS -fsanitize=address,undefined -fno-sanitize-recover=all
      -fno-omit-frame-pointer)
endif()

# ---- MAVLink C headers, generated from the dialect at build time ---------------------------
find_package(Python3 COMPONENTS Interpreter REQUIRED)
execute_process(COMMAND "${Python3_EXECUTABLE}" -c "import pymavlink.generator.mavgen"
                RESULT_VARIABLE _ratfw_pymavlink OUTPUT_QUIET ERROR_QUIET)
if(NOT _ratfw_pymavlink EQUAL 0)
  message(FATAL_ERROR "pymavlink is needed to generate the MAVLink headers, but "
          "'${Python3_EXECUTABLE}' cannot import it. Install it (pip install pymavlink) or "
          "point -DPython3_EXECUTABLE= at a Python that has it.")
endif()

set(RATFW_XML "${CMAKE_CURRENT_SOURCE_DIR}/protocol/rat_hil.xml")
set(RATFW_MAVLINK_DIR "${CMAKE_CURRENT_BINARY_DIR}/mavlink")
set(RATFW_MAVLINK_STAMP "${CMAKE_CURRENT_BINARY_DIR}/mavlink.stamp")
add_custom_command(
  OUTPUT "${RATFW_MAVLINK_STAMP}"
  BYPRODUCTS "${RATFW_MAVLINK_DIR}/rat_hil/mavlink.h" "${RATFW_MAVLINK_DIR}/mavlink_types.h"
  COMMAND "${CMAKE_COMMAND}" -E rm -rf "${RATFW_MAVLINK_DIR}"
  COMMAND "${Python3_EXECUTABLE}" -m pymavlink.tools.mavgen --lang C --wire-protocol 2.0
          -o "${RATFW_MAVLINK_DIR}" "${RATFW_XML}"
  COMMAND "${CMAKE_COMMAND}" -E touch "${RATFW_MAVLINK_STAMP}"
  DEPENDS "${RATFW_XML}" "${CMAKE_CURRENT_SOURCE_DIR}/protocol/minimal.xml"
  COMMENT "mavgen: C headers from protocol/rat_hil.xml"
  VERBATIM)
add_custom_target(ratfw_mavlink DEPENDS "${RATFW_MAVLINK_STAMP}")

# ---- CAN frame layouts, generated from the DBC at build time (cantools) ------------------------
set(RATFW_DBC "${CMAKE_CURRENT_SOURCE_DIR}/protocol/rat_hil.dbc")
set(RATFW_CAN_DIR "${CMAKE_CURRENT_BINARY_DIR}/can")
# An installed package carries the code its own build generated (protocol/can-generated, with
# the DBC's hash): the plain install has no cantools (a build requirement, not a runtime one),
# and `rat-hil hitl` builds the firmware image from the installed sources.
set(RATFW_CAN_SHIPPED "${CMAKE_CURRENT_SOURCE_DIR}/protocol/can-generated")
file(SHA256 "${RATFW_DBC}" RATFW_DBC_SHA256)
execute_process(COMMAND "${Python3_EXECUTABLE}" -c "import cantools"
                RESULT_VARIABLE _ratfw_cantools OUTPUT_QUIET ERROR_QUIET)
set(_ratfw_shipped_sha "")
if(EXISTS "${RATFW_CAN_SHIPPED}/rat_hil.dbc.sha256")
  file(READ "${RATFW_CAN_SHIPPED}/rat_hil.dbc.sha256" _ratfw_shipped_sha)
  string(STRIP "${_ratfw_shipped_sha}" _ratfw_shipped_sha)
endif()
# --node FIRMWARE: pack functions for what the firmware sends, unpack for what it receives
# (no SITL truth, the only double signals, so no double arithmetic on the MCU either).
if(_ratfw_cantools EQUAL 0)
  add_custom_command(
    OUTPUT "${RATFW_CAN_DIR}/rat_hil_can.c" "${RATFW_CAN_DIR}/rat_hil_can.h"
    COMMAND "${CMAKE_COMMAND}" -E make_directory "${RATFW_CAN_DIR}"
    COMMAND "${Python3_EXECUTABLE}" -m cantools generate_c_source --database-name rat_hil_can
            --node FIRMWARE -o "${RATFW_CAN_DIR}" "${RATFW_DBC}"
    DEPENDS "${RATFW_DBC}"
    COMMENT "cantools: C frame code from protocol/rat_hil.dbc"
    VERBATIM)
elseif(_ratfw_shipped_sha STREQUAL RATFW_DBC_SHA256)
  add_custom_command(
    OUTPUT "${RATFW_CAN_DIR}/rat_hil_can.c" "${RATFW_CAN_DIR}/rat_hil_can.h"
    COMMAND "${CMAKE_COMMAND}" -E make_directory "${RATFW_CAN_DIR}"
    COMMAND "${CMAKE_COMMAND}" -E copy "${RATFW_CAN_SHIPPED}/rat_hil_can.c"
            "${RATFW_CAN_SHIPPED}/rat_hil_can.h" "${RATFW_CAN_DIR}"
    DEPENDS "${RATFW_DBC}" "${RATFW_CAN_SHIPPED}/rat_hil_can.c"
    COMMENT "CAN frame code as the package's build generated it from protocol/rat_hil.dbc"
    VERBATIM)
else()
  message(FATAL_ERROR "cantools is needed to generate the CAN frame code, but "
          "'${Python3_EXECUTABLE}' cannot import it, and no copy generated from this "
          "protocol/rat_hil.dbc is shipped. Install it (pip install cantools) or "
          "point -DPython3_EXECUTABLE= at a Python that has it.")
endif()
add_custom_target(ratfw_can_gen DEPENDS "${RATFW_CAN_DIR}/rat_hil_can.c")

# ---- the core -------------------------------------------------------------------------------
# The core proper (ratfw_objects) builds without any transport: it reaches its link through
# the ops table in ratfw_t (core/src/ratfw_link_api.h). The transports are ratfw_link_objects.
# One file per topic (docs/architecture.md, "Firmware core files"); core/src/ratfw_internal.h
# declares what they share.
set(RATFW_CORE_SOURCES
    core/src/ratfw.c
    core/src/ratfw_calib.c
    core/src/ratfw_config.c
    core/src/ratfw_outputs.c
    core/src/ratfw_session.c
    core/src/ratfw_state.c
    core/src/ratfw_status.c
    core/src/ratfw_tick.c
    core/src/ratfw_cluster.c
    core/src/ratfw_estimator.c
    core/src/ratfw_imu_calib.c
    core/src/ratfw_servo.c)
set(RATFW_LINK_SOURCES)
if(RATFW_LINK_MAVLINK)
  # ratfw_init (the core with MAVLink, its default link) exists where that transport does
  list(APPEND RATFW_CORE_SOURCES core/src/ratfw_init.c)
  list(APPEND RATFW_LINK_SOURCES core/src/ratfw_link_mavlink.c)
endif()
if(RATFW_LINK_CAN)
  list(APPEND RATFW_LINK_SOURCES core/src/ratfw_link_can.c "${RATFW_CAN_DIR}/rat_hil_can.c")
endif()

# Object libraries once, used by the static library (tests, MCU-like use) and the shared one.
add_library(ratfw_objects OBJECT ${RATFW_CORE_SOURCES})
add_library(ratfw_link_objects OBJECT ${RATFW_LINK_SOURCES})
target_link_libraries(ratfw_link_objects PUBLIC ratfw_objects)
add_dependencies(ratfw_objects ratfw_mavlink) # ratfw.h includes the generated mavlink_types.h
add_dependencies(ratfw_link_objects ratfw_mavlink ratfw_can_gen)
# The generated CAN code compiles clean with the core's warning set (checked by the build:
# -Werror); only its header is a system include, like MAVLink's.
target_include_directories(ratfw_link_objects SYSTEM PRIVATE "${RATFW_CAN_DIR}")
if(NOT CMAKE_CROSSCOMPILING) # the host's shared library; an MCU image is not PIC
  set_target_properties(ratfw_objects ratfw_link_objects PROPERTIES POSITION_INDEPENDENT_CODE ON)
endif()
target_include_directories(ratfw_objects PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}/core/include")
# Generated code is never edited; it is included as a system directory so that our strict
# warning set applies to our code only.
target_include_directories(ratfw_objects SYSTEM PUBLIC "${RATFW_MAVLINK_DIR}")
# MAVLink 2 signing: the firmware verifies the host's signatures with the library's SHA-256
# check (docs/protocol.md section 13); its own frames go out unsigned, so the signing of
# outgoing packets stays out of the core.
target_compile_definitions(ratfw_link_objects PRIVATE MAVLINK_NO_SIGN_PACKET)
# The watchdog may be switched off from the link (RAT_CONFIG_SET watchdog_ticks 0) only in a
# debug build made for that; never in the SITL's or the robot's firmware.
option(RATFW_ALLOW_WATCHDOG_OFF "Debug build: the link may switch the watchdog off" OFF)
if(RATFW_ALLOW_WATCHDOG_OFF)
  target_compile_definitions(ratfw_objects PUBLIC RATFW_ALLOW_WATCHDOG_OFF)
endif()
target_compile_options(ratfw_objects PUBLIC ${RATFW_FP_FLAGS} ${RATFW_SAN_FLAGS})
target_link_options(ratfw_objects PUBLIC ${RATFW_SAN_FLAGS})
foreach(_t ratfw_objects ratfw_link_objects)
  target_compile_options(${_t} PRIVATE ${RATFW_WARNINGS})
  if(RATFW_STACK_USAGE)
    target_compile_options(${_t} PRIVATE -fstack-usage -fcallgraph-info=su)
  endif()
  if(RATFW_LIBFUZZER)
    # coverage instrumentation of the core for libFuzzer (the target links -fsanitize=fuzzer)
    target_compile_options(${_t} PRIVATE -fsanitize=fuzzer-no-link)
  endif()
endforeach()

add_library(ratfw_core STATIC $<TARGET_OBJECTS:ratfw_objects> $<TARGET_OBJECTS:ratfw_link_objects>)
target_link_libraries(ratfw_core PUBLIC ratfw_objects m)
# which links it has, for the ports (ports/cortex-m/ratfw_port.h)
target_compile_definitions(ratfw_core INTERFACE RATFW_LINK_MAVLINK=${RATFW_LINK_MAVLINK}
                           RATFW_LINK_CAN=${RATFW_LINK_CAN})
# The core without a transport (tests/test_nolink.c: it builds and ticks with a port's table).
add_library(ratfw_core_nolink STATIC $<TARGET_OBJECTS:ratfw_objects>)
target_link_libraries(ratfw_core_nolink PUBLIC ratfw_objects m)

if(RATFW_BUILD_TESTS)
  enable_testing()
endif()

if(RATFW_WITH_POLICY)
  if(NOT RATFW_BUILD_TESTS)
    set(RATFW_POLICY_TESTS OFF CACHE BOOL "Build the policy's C tests" FORCE)
  endif()
  add_subdirectory(policy)
  # the generated policy and the on-board loop: static, position-independent (libratfw.so)
  if(NOT CMAKE_CROSSCOMPILING)
    set_target_properties(ratfw_policy PROPERTIES POSITION_INDEPENDENT_CODE ON)
  endif()
  target_compile_options(ratfw_policy PRIVATE ${RATFW_SAN_FLAGS})
  if(RATFW_STACK_USAGE)
    target_compile_options(ratfw_policy PRIVATE -fstack-usage -fcallgraph-info=su)
  endif()
  target_compile_definitions(ratfw_objects PUBLIC RATFW_WITH_POLICY)
  target_link_libraries(ratfw_objects PUBLIC ratfw_policy)
  add_dependencies(ratfw_objects ratfw_policy) # policy.h first when it is generated
endif()

# the device drivers (PCA9685, MPU-6050, ADS1x15, GPIO feet, board): library ratdrv, its tests
add_subdirectory(drivers)
# the board layer over the drivers (ports/linux, the Cortex-M driver board, sitl --devices)
add_subdirectory(ports/board)
if(RATFW_BUILD_HOST)
  add_subdirectory(ports/host)
endif()
if(RATFW_BUILD_CORTEX_M)
  add_subdirectory(ports/cortex-m)
endif()
if(RATFW_BUILD_QEMU)
  add_subdirectory(ports/qemu-netduinoplus2)
endif()
if(RATFW_BUILD_LINUX)
  add_subdirectory(ports/linux)
endif()

if(RATFW_BUILD_TOOLS AND NOT CMAKE_CROSSCOMPILING)
  add_subdirectory(tools) # host tools (golden vectors)
endif()

if(RATFW_PYTHON_PACKAGE)
  # rat_hil/native/build.py finds rat_hil/_native/libratfw.so; the sources let an installed
  # rat-hil build a firmware with an on-board policy into the user's cache directory.
  install(TARGETS ratfw LIBRARY DESTINATION rat_hil/_native)
  install(FILES CMakeLists.txt CMakePresets.json DESTINATION rat_hil/_native/firmware)
  install(DIRECTORY core protocol policy cmake drivers DESTINATION rat_hil/_native/firmware)
  # the CAN code this build generated, for firmware builds from the installed sources
  file(WRITE "${CMAKE_CURRENT_BINARY_DIR}/rat_hil.dbc.sha256" "${RATFW_DBC_SHA256}\n")
  install(FILES "${RATFW_CAN_DIR}/rat_hil_can.c" "${RATFW_CAN_DIR}/rat_hil_can.h"
                "${CMAKE_CURRENT_BINARY_DIR}/rat_hil.dbc.sha256"
          DESTINATION rat_hil/_native/firmware/protocol/can-generated)
  install(DIRECTORY ports/host ports/cortex-m ports/qemu-netduinoplus2 ports/board
          ports/linux
          DESTINATION rat_hil/_native/firmware/ports) # the HITL image builds from these
endif()

if(RATFW_BUILD_TESTS)
  add_subdirectory(tests)
endif()
