/* ratfw_version.h - firmware version (keep in step with project(VERSION) in CMakeLists.txt). */
#ifndef RATFW_VERSION_H
#define RATFW_VERSION_H

#define RATFW_VERSION_MAJOR 0
#define RATFW_VERSION_MINOR 1
#define RATFW_VERSION_PATCH 0
/** major << 16 | minor << 8 | patch, as sent in RAT_INFO.firmware_version. */
#define RATFW_VERSION_U32                                                                    \
    ((((unsigned long)RATFW_VERSION_MAJOR) << 16) | (((unsigned long)RATFW_VERSION_MINOR) << 8) | \
     ((unsigned long)RATFW_VERSION_PATCH))

/** Protocol version (equals RAT_PROTOCOL_VERSION of firmware/protocol/rat_hil.xml). */
#define RATFW_PROTOCOL_VERSION 1

#endif /* RATFW_VERSION_H */
