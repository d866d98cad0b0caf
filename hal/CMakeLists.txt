# Sample backends: one interface (backend.hpp, sample.hpp, the bus Device in device.hpp)
# and the configuration they are built from (config.hpp), one folder per implementation:
# spidev, i2cdev, gpio (libgpiod data-ready), chips (ADXL355 driver), chip (SPI/I2C epoch
# assembly), can (SocketCAN), candump (log replay through the CAN decoder). hal depends
# on base alone; the replay of the core log format and the factory that builds a backend
# from the config are the daemon's (src/daemon/).
pkg_check_modules(GPIODCXX REQUIRED IMPORTED_TARGET libgpiodcxx>=1.6)

# Included as "hal/...", like the src/ modules are included by folder. io parses into
# hal/config.hpp without linking hal.
add_library(gfimu_hal_config INTERFACE)
target_include_directories(gfimu_hal_config INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/..)

add_library(gfimu_hal
  spidev/spi_device.cpp
  i2cdev/i2c_device.cpp
  gpio/data_ready.cpp
  chips/adxl355.cpp
  chip/chip_backend.cpp
  can/can_frame.cpp
  can/epoch_assembler.cpp
  can/can_socket.cpp
  can/can_backend.cpp
  candump/candump.cpp)
target_link_libraries(gfimu_hal PUBLIC gfimu_hal_config gfimu_base PRIVATE PkgConfig::GPIODCXX spdlog::spdlog gfimu_warnings)
