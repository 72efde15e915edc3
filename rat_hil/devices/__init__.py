"""Register-level models of the robot's board parts on a simulated I2C bus.

``bus.I2CBus`` carries combined write-then-read transfers to the models at their addresses,
keeps a simulated clock that each transfer advances by its bus time, counts bytes, and
injects faults (NACK storms, a stuck bus, timeouts). The models (``pca9685.PCA9685``,
``mpu6050.MPU6050``, ``ads1x15.ADS1x15``) are written from the datasheets; each docstring
says what it leaves out. The C drivers (firmware/drivers) run against them through
``driver_lib`` (ctypes), Adafruit's CircuitPython drivers through ``circuitpython``.
"""
