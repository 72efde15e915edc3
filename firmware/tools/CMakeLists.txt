# Host tools (not firmware): the golden-vector generator/decoder used by tests/test_protocol.py.
add_executable(ratfw_vectors ratfw_vectors.c)
target_link_libraries(ratfw_vectors PRIVATE ratfw_core)
target_compile_options(ratfw_vectors PRIVATE -Wall -Wextra -Werror -pedantic)
# The cost of MAVLink 2 signing on the receive path (rat_hil/bench/signing_cost.py).
add_executable(ratfw_signbench ratfw_signbench.c)
target_link_libraries(ratfw_signbench PRIVATE ratfw_core)
target_compile_options(ratfw_signbench PRIVATE -Wall -Wextra -Werror -pedantic)
