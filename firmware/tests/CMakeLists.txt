# C unit tests and fuzzing of the firmware core (ctest).
set(RATFW_TEST_WARNINGS -Wall -Wextra -Werror -pedantic)

function(ratfw_test name)
  add_executable(${name} ${name}.c)
  target_link_libraries(${name} PRIVATE ratfw_core)
  target_compile_options(${name} PRIVATE ${RATFW_TEST_WARNINGS})
  add_test(NAME ${name} COMMAND ${name})
endfunction()

ratfw_test(test_cluster)
ratfw_test(test_estimator)
ratfw_test(test_servo)
ratfw_test(test_fw)
ratfw_test(test_link)
ratfw_test(test_imu_calib)
ratfw_test(test_foot_calib)
ratfw_test(test_est_legs)
ratfw_test(test_est_servo)

# The core without a transport: a recording ops table of the test is its link.
add_executable(test_nolink test_nolink.c)
target_link_libraries(test_nolink PRIVATE ratfw_core_nolink)
target_include_directories(test_nolink PRIVATE "${PROJECT_SOURCE_DIR}/core/src")
target_compile_options(test_nolink PRIVATE ${RATFW_TEST_WARNINGS})
add_test(NAME test_nolink COMMAND test_nolink)

# Seeded mutation fuzzer: a short run in ctest, a long run with
#   <build>/tests/fuzz_rx 1000000 <seed>
add_executable(fuzz_rx fuzz_rx.c)
target_link_libraries(fuzz_rx PRIVATE ratfw_core)
target_compile_options(fuzz_rx PRIVATE ${RATFW_TEST_WARNINGS})
add_test(NAME fuzz_rx_short COMMAND fuzz_rx ${RATFW_FUZZ_ITERATIONS} 1)
add_test(NAME fuzz_rx_short_seed2 COMMAND fuzz_rx ${RATFW_FUZZ_ITERATIONS} 2)

# Seeded random frame records into the CAN transport (ratfw_link_can.c).
add_executable(fuzz_can fuzz_can.c)
target_link_libraries(fuzz_can PRIVATE ratfw_core)
target_compile_options(fuzz_can PRIVATE ${RATFW_TEST_WARNINGS})
add_test(NAME fuzz_can_short COMMAND fuzz_can ${RATFW_FUZZ_ITERATIONS} 1)
add_test(NAME fuzz_can_short_seed2 COMMAND fuzz_can ${RATFW_FUZZ_ITERATIONS} 2)

if(RATFW_LIBFUZZER)
  if(NOT CMAKE_C_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "RATFW_LIBFUZZER needs clang (use the host-fuzz preset)")
  endif()
  add_executable(fuzz_libfuzzer fuzz_libfuzzer.c)
  target_link_libraries(fuzz_libfuzzer PRIVATE ratfw_core)
  target_compile_options(fuzz_libfuzzer PRIVATE ${RATFW_TEST_WARNINGS} -fsanitize=fuzzer)
  target_link_options(fuzz_libfuzzer PRIVATE -fsanitize=fuzzer)
  add_test(NAME fuzz_libfuzzer_short COMMAND fuzz_libfuzzer -runs=20000 -seed=1)
endif()

# The Cortex-M port's flash calibration record (ports/cortex-m/ratfw_port_calib.c) and its
# main loop (main.c without main(), this test as the board), built for the host with the
# port's warning set.
set(RATFW_CM_DIR "${PROJECT_SOURCE_DIR}/ports/cortex-m")
add_executable(test_port_calib test_port_calib.c "${RATFW_CM_DIR}/ratfw_port_calib.c")
add_executable(test_port_main test_port_main.c "${RATFW_CM_DIR}/main.c"
               "${RATFW_CM_DIR}/ratfw_port_calib.c")
target_compile_definitions(test_port_main PRIVATE RATFW_PORT_NO_MAIN)
# host_side.h's helpers for the direct-call tests (host_drain, host_action, ...) stay unused
set_source_files_properties(test_port_main.c PROPERTIES COMPILE_OPTIONS -Wno-unused-function)
foreach(_t test_port_calib test_port_main)
  target_link_libraries(${_t} PRIVATE ratfw_core)
  target_include_directories(${_t} PRIVATE "${RATFW_CM_DIR}")
  target_compile_options(${_t} PRIVATE ${RATFW_TEST_WARNINGS})
  add_test(NAME ${_t} COMMAND ${_t})
endforeach()
# the port's own sources with the firmware's full warning set, as in the image
set_source_files_properties("${RATFW_CM_DIR}/main.c" "${RATFW_CM_DIR}/ratfw_port_calib.c"
                            TARGET_DIRECTORY test_port_calib test_port_main
                            PROPERTIES COMPILE_OPTIONS "${RATFW_WARNINGS}")
