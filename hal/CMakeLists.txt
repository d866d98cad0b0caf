# Sample backends (see ../shared/DESIGN.md): one interface (backend.hpp, sample.hpp, the
# bus Device in device.hpp), one folder per implementation: replay, spidev, i2cdev, gpio
# (libgpiod data-ready), chips (ADXL355 driver), chip (SPI/I2C epoch assembly), can
# (SocketCAN), candump (log replay through the CAN decoder).
pkg_check_modules(GPIODCXX REQUIRED IMPORTED_TARGET libgpiodcxx>=1.6)

add_library(gfimu_hal
  replay/replay_backend.cpp
  spidev/spi_device.cpp
  i2cdev/i2c_device.cpp
  gpio/data_ready.cpp
  chips/adxl355.cpp
  chip/chip_backend.cpp
  can/can_frame.cpp
  can/epoch_assembler.cpp
  can/can_socket.cpp
  can/can_backend.cpp
  candump/candump.cpp
  factory.cpp)
# Included as "hal/...", like the src/ modules are included by folder.
target_include_directories(gfimu_hal PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
# replay reads the core log format (io/log_csv.hpp); the factory reads the Config.
target_link_libraries(gfimu_hal PUBLIC gfimu_io PRIVATE PkgConfig::GPIODCXX spdlog::spdlog gfimu_warnings)
