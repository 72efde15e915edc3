# Cross toolchain for ports/linux on a 64-bit Raspberry Pi (Zero 2 W / 3 / 4): Debian's
# gcc-aarch64-linux-gnu. The image is static (RATFW_LINUX_STATIC), so qemu-aarch64-static runs
# it on the build machine (`rat-hil hitl --board linux-aarch64`) and a Pi runs it without
# matching libraries; libgpiod is then left out (no arm64 library on the build machine).
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(RATFW_LINUX_STATIC ON CACHE BOOL "ports/linux: a static executable")
