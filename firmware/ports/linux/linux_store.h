/* linux_store.h - the Linux port's storage: files in a state directory (default
 * /var/lib/rat-fw), each written atomically (a temporary file in the same directory, fsync,
 * rename over the old one, fsync of the directory), so a power cut leaves the old file or the
 * new one, never a torn one:
 *
 *   calibration.bin  the calibration record of ports/cortex-m/ratfw_port_calib.h (servo
 *                    table, IMU, foot thresholds; magic, version, CRC-32)
 *   signing.key      32-byte MAVLink signing key + the newest signing timestamp (u64 LE),
 *                    the SITL's --key-file format; mode 0600 */
#ifndef LINUX_STORE_H
#define LINUX_STORE_H

#include <stddef.h>
#include <stdint.h>

#define LINUX_STORE_CALIB "calibration.bin"
#define LINUX_STORE_KEY "signing.key"

/** Write n bytes to dir/name atomically with this mode; 0 on success, -1 (errno) otherwise. */
int linux_store_write(const char *dir, const char *name, const void *data, size_t n,
                      unsigned mode);
/** Read up to cap bytes of dir/name; the bytes read, 0 if the file does not exist, -1 on error. */
long linux_store_read(const char *dir, const char *name, void *buf, size_t cap);

#endif /* LINUX_STORE_H */
