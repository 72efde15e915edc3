# ports/board: the board layer of the ports with real drivers (ratboard: firmware/drivers
# behind the core's tick; ratboard_status: RAT_BOARD_STATUS), shared by ports/linux,
# ports/cortex-m's driver board and the SITL's --devices (libratdrv.so). It uses the core's
# types (ratfw.h), not its code: linking the object library ratfw_objects brings its include
# directories (the generated MAVLink headers as system ones), not its objects.
add_library(ratboard_objects OBJECT ratboard.c ratboard_status.c)
target_include_directories(ratboard_objects PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(ratboard_objects PUBLIC ratdrv_objects ratfw_objects)
add_dependencies(ratboard_objects ratfw_mavlink)
target_compile_options(ratboard_objects PRIVATE ${RATFW_WARNINGS})
target_compile_definitions(ratboard_objects PRIVATE MAVLINK_NO_SIGN_PACKET
                           MAVLINK_NO_SIGNATURE_CHECK)
if(NOT CMAKE_CROSSCOMPILING)
  set_target_properties(ratboard_objects PROPERTIES POSITION_INDEPENDENT_CODE ON)
endif()
add_library(ratboard STATIC $<TARGET_OBJECTS:ratboard_objects>)
target_link_libraries(ratboard PUBLIC ratboard_objects ratdrv)
