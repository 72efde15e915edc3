/* ports of the drivers to the host: what the ctypes mirrors check before use
 * (rat_hil/devices/driver_lib.py). */
#include "ratdrv/ratdrv_board.h"

#include <stddef.h>

size_t ratdrv_host_sizeof(int kind);

/** sizeof of the structs the binding mirrors (0: unknown kind). */
size_t ratdrv_host_sizeof(int kind)
{
    switch (kind) {
    case 0: return sizeof(ratdrv_i2c_t);
    case 1: return sizeof(ratdrv_pca9685_t);
    case 2: return sizeof(ratdrv_mpu6050_t);
    case 3: return sizeof(ratdrv_ads1x15_t);
    case 4: return sizeof(ratdrv_gpio_feet_t);
    case 5: return sizeof(ratdrv_board_t);
    case 6: return sizeof(ratdrv_board_sample_t);
    default: return 0u;
    }
}
