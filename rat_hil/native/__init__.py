"""The C core (libratfw, built at install by the firmware's CMake) as Python sees it: the
ctypes binding, the firmware builds and the mirrors of the C structures."""
