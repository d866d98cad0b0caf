# Sample backends (the daemon issue adds replay; the hardware issue adds spidev,
# i2c-dev, SocketCAN and libgpiod backends).
