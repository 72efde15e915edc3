"""The C core (libratfw, built at install by the firmware's CMake) as Python sees it: the
ctypes binding and the core's pure functions (binding), the whole firmware (firmware), the
firmware builds (build) and the mirrors of the C structures (structs)."""
