# ports/qemu-netduinoplus2: the HITL image, ratfw_hitl.elf - the whole core (+ the on-board
# policy with RATFW_WITH_POLICY) with a board whose drivers are the simulator, for QEMU's
# netduinoplus2 machine (STM32F405, Cortex-M4F; the memory map of ports/cortex-m's linker
# script).  Run by `rat-hil hitl` (rat_hil/sim/hitl.py); build with the `qemu-netduinoplus2`
# preset or the toolchain file and -DRATFW_BUILD_QEMU=ON.
if(NOT CMAKE_C_COMPILER_ID STREQUAL "GNU" OR NOT CMAKE_CROSSCOMPILING)
  message(FATAL_ERROR "ports/qemu-netduinoplus2 needs arm-none-eabi-gcc: configure with "
          "--toolchain firmware/cmake/arm-none-eabi.cmake (or the qemu-netduinoplus2 preset)")
endif()
set(_cm "${CMAKE_CURRENT_SOURCE_DIR}/../cortex-m")
add_executable(ratfw_hitl hitl_board.c "${_cm}/startup.c")
set_target_properties(ratfw_hitl PROPERTIES SUFFIX ".elf")
target_include_directories(ratfw_hitl PRIVATE "${_cm}")
target_compile_options(ratfw_hitl PRIVATE ${RATFW_WARNINGS})
# the board packs and parses the simulator bus with the generated MAVLink code, as the core
target_compile_definitions(ratfw_hitl PRIVATE MAVLINK_NO_SIGN_PACKET MAVLINK_NO_SIGNATURE_CHECK)
target_link_libraries(ratfw_hitl PRIVATE ratfw_core)
# instruction count of the estimator step without touching the core (hitl_board.c)
target_link_options(ratfw_hitl PRIVATE -Wl,--wrap=ratfw_est_step)
if(RATFW_WITH_POLICY)
  # instruction count of the on-board policy step without touching the core (hitl_board.c)
  target_link_options(ratfw_hitl PRIVATE -Wl,--wrap=ratfw_auto_step)
endif()
set(_ld "${_cm}/cortex_m4.ld")
target_link_options(ratfw_hitl PRIVATE "-T${_ld}"
                    "-Wl,-Map=$<TARGET_FILE_DIR:ratfw_hitl>/ratfw_hitl.map" -Wl,--print-memory-usage)
set_target_properties(ratfw_hitl PROPERTIES LINK_DEPENDS "${_ld}")

# The drivers' instructions per tick on the Cortex-M4F (drivers_bench.c): firmware/drivers and
# the board layer against the fake chips of the drivers' unit tests, no core; a bare image that
# prints its counts over semihosting and exits. Run by rat_hil/bench/drivers_cm4.py.
add_executable(ratdrv_bench drivers_bench.c "${_cm}/startup.c"
               "${PROJECT_SOURCE_DIR}/drivers/tests/fake_chips.c")
set_target_properties(ratdrv_bench PROPERTIES SUFFIX ".elf")
target_include_directories(ratdrv_bench PRIVATE "${PROJECT_SOURCE_DIR}/drivers/tests")
target_compile_options(ratdrv_bench PRIVATE ${RATFW_WARNINGS})
target_link_libraries(ratdrv_bench PRIVATE ratboard)
target_link_options(ratdrv_bench PRIVATE "-T${_ld}")
set_target_properties(ratdrv_bench PROPERTIES LINK_DEPENDS "${_ld}")
