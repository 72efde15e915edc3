# firmware/policy: the generated MLP policy (rat-hil export --c) and the on-board loop that
# runs it (ratfw_autonomous.c).  Standalone:
#   cmake -S firmware/policy -B build/policy -DRATFW_POLICY_DIR=/path/to/generated
#   cmake --build build/policy && ctest --test-dir build/policy
# or from the firmware build: add_subdirectory(policy) with RATFW_POLICY_DIR set.
# Instead of RATFW_POLICY_DIR, RATFW_POLICY_ONNX=policy.onnx generates the C at build time
# (needs a Python with onnx and onnxruntime: -DPython3_EXECUTABLE=...).
cmake_minimum_required(VERSION 3.20)
if(CMAKE_SOURCE_DIR STREQUAL CMAKE_CURRENT_SOURCE_DIR)
  project(ratfw_policy LANGUAGES C)
  set(CMAKE_C_STANDARD 99)
  set(CMAKE_C_STANDARD_REQUIRED ON)
  set(CMAKE_C_EXTENSIONS OFF)
  enable_testing()
endif()

set(RATFW_POLICY_DIR "" CACHE PATH "directory with policy.h and policy.c from rat-hil export --c")
set(RATFW_POLICY_ONNX "" CACHE FILEPATH "ONNX policy to generate policy.c from at build time")
option(RATFW_POLICY_TESTS "Build the policy's C tests (need the vectors headers)" ON)

get_filename_component(_ratfw_fw_dir "${CMAKE_CURRENT_SOURCE_DIR}/.." ABSOLUTE)
get_filename_component(_ratfw_repo "${_ratfw_fw_dir}/.." ABSOLUTE)

if(RATFW_POLICY_ONNX)
  find_package(Python3 COMPONENTS Interpreter REQUIRED)
  set(RATFW_POLICY_DIR "${CMAKE_CURRENT_BINARY_DIR}/generated")
  add_custom_command(
    OUTPUT "${RATFW_POLICY_DIR}/policy.c" "${RATFW_POLICY_DIR}/policy.h"
           "${RATFW_POLICY_DIR}/policy_vectors.h"
    COMMAND "${CMAKE_COMMAND}" -E env "PYTHONPATH=${_ratfw_repo}"
            "${Python3_EXECUTABLE}" -m rat_hil.policy.to_c "${RATFW_POLICY_ONNX}" "${RATFW_POLICY_DIR}"
            --vectors 32
    DEPENDS "${RATFW_POLICY_ONNX}"
    COMMENT "rat_hil.policy.to_c: C policy from ${RATFW_POLICY_ONNX}"
    VERBATIM)
elseif(NOT RATFW_POLICY_DIR)
  message(FATAL_ERROR "set RATFW_POLICY_DIR (output of `rat-hil export ... --c DIR`) "
          "or RATFW_POLICY_ONNX")
elseif(NOT EXISTS "${RATFW_POLICY_DIR}/policy.c")
  message(FATAL_ERROR "${RATFW_POLICY_DIR}/policy.c not found: run `rat-hil export ... --c`")
endif()

# Same strictness and float semantics as the firmware core (no FMA contraction).
set(RATFW_POLICY_WARNINGS -Wall -Wextra -Werror -pedantic -Wshadow -Wconversion
    -Wno-sign-conversion -Wstrict-prototypes -Wmissing-prototypes -Wundef -Wdouble-promotion)
set(RATFW_POLICY_FP_FLAGS -ffp-contract=off -fno-fast-math)

add_library(ratfw_policy STATIC "${RATFW_POLICY_DIR}/policy.c" ratfw_autonomous.c)
target_include_directories(ratfw_policy PUBLIC "${RATFW_POLICY_DIR}"
                           "${CMAKE_CURRENT_SOURCE_DIR}" "${_ratfw_fw_dir}/core/include")
target_compile_options(ratfw_policy PRIVATE ${RATFW_POLICY_WARNINGS}
                       PUBLIC ${RATFW_POLICY_FP_FLAGS})

if(RATFW_POLICY_TESTS AND NOT CMAKE_CROSSCOMPILING)
  if(RATFW_POLICY_ONNX OR EXISTS "${RATFW_POLICY_DIR}/policy_vectors.h")
    add_executable(test_policy_vectors tests/test_policy_vectors.c)
    target_link_libraries(test_policy_vectors PRIVATE ratfw_policy)
    target_compile_options(test_policy_vectors PRIVATE ${RATFW_POLICY_WARNINGS})
    add_test(NAME policy_vectors COMMAND test_policy_vectors)
  endif()
  if(EXISTS "${RATFW_POLICY_DIR}/autonomous_vectors.h")
    add_executable(test_autonomous tests/test_autonomous.c)
    target_link_libraries(test_autonomous PRIVATE ratfw_policy)
    target_compile_options(test_autonomous PRIVATE ${RATFW_POLICY_WARNINGS})
    add_test(NAME policy_autonomous COMMAND test_autonomous)
  endif()
  if(TARGET ratfw_core)
    # autonomous mode in the firmware's state machine, over its link (firmware build with
    # RATFW_WITH_POLICY only)
    add_executable(test_auto_mode tests/test_auto_mode.c)
    target_link_libraries(test_auto_mode PRIVATE ratfw_core)
    target_include_directories(test_auto_mode PRIVATE "${_ratfw_fw_dir}/tests")
    target_compile_options(test_auto_mode PRIVATE -Wall -Wextra -Werror -pedantic)
    add_test(NAME policy_auto_mode COMMAND test_auto_mode)
  endif()
endif()
