# Toolchain file: Cortex-M4F with the GNU Arm Embedded toolchain (arm-none-eabi-gcc).
#   cmake -S firmware -B firmware/build/cortex-m4 --toolchain firmware/cmake/arm-none-eabi.cmake
# or the `cortex-m4` preset.  Flags: -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16
# -mfloat-abi=hard (single-precision FPU, hard-float ABI); the build type sets -Os
# (MinSizeRel).  Sections per function/object, so that --gc-sections drops what the image
# does not call.
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)
set(CMAKE_C_COMPILER arm-none-eabi-gcc)
set(CMAKE_ASM_COMPILER arm-none-eabi-gcc)
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY) # no startup code for the test programs
set(RATFW_CPU_FLAGS "-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard")
set(CMAKE_C_FLAGS_INIT "${RATFW_CPU_FLAGS} -ffunction-sections -fdata-sections")
set(CMAKE_EXE_LINKER_FLAGS_INIT
    "${RATFW_CPU_FLAGS} -nostartfiles --specs=nano.specs --specs=nosys.specs -Wl,--gc-sections")
set(CMAKE_C_FLAGS_MINSIZEREL_INIT "-Os")
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
