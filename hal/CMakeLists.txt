# Sample backends: one interface (backend.hpp, sample.hpp, the bus Device in device.hpp)
# and the configuration they are built from (config.hpp), one folder per implementation:
# spidev, i2cdev, gpio (libgpiod data-ready), chips (ADXL355 driver), chip (SPI/I2C epoch
# assembly), can (SocketCAN), candump (log replay through the CAN decoder), timing (the
# per-node sample offsets STATUS reports). hal depends on base alone; the replay of the
# core log format and the factory that builds a backend from the config are the daemon's
# (src/daemon/).
pkg_check_modules(GPIODCXX REQUIRED IMPORTED_TARGET libgpiodcxx>=1.6)
# The data-ready line has one implementation per libgpiod C++ API (hal/gpio/gpiod_edges.hpp):
# 1.6 (bookworm) and 2.x (trixie, Raspberry Pi OS), which share no API. GFIMU_GPIOD_API
# records the choice for scripts (scripts/dev/gpiod2-check.sh).
if(GPIODCXX_VERSION VERSION_GREATER_EQUAL 3)
  message(FATAL_ERROR "libgpiodcxx ${GPIODCXX_VERSION}: only the 1.6 and 2.x C++ APIs are supported")
elseif(GPIODCXX_VERSION VERSION_GREATER_EQUAL 2)
  set(GFIMU_GPIOD_API 2)
  set(gfimu_gpiod_edges gpio/gpiod_edges_v2.cpp)
else()
  set(GFIMU_GPIOD_API 1)
  set(gfimu_gpiod_edges gpio/gpiod_edges_v1.cpp)
endif()
set(GFIMU_GPIOD_API ${GFIMU_GPIOD_API} CACHE INTERNAL "libgpiod C++ API of the data-ready line (1 or 2)")
message(STATUS "libgpiodcxx ${GPIODCXX_VERSION}: data-ready line on the libgpiod v${GFIMU_GPIOD_API} API (${gfimu_gpiod_edges})")

# Included as "hal/...", like the src/ modules are included by folder. io parses into
# hal/config.hpp without linking hal.
add_library(gfimu_hal_config INTERFACE)
target_include_directories(gfimu_hal_config INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/..)

add_library(gfimu_hal
  spidev/spi_device.cpp
  i2cdev/i2c_device.cpp
  gpio/data_ready.cpp
  ${gfimu_gpiod_edges}
  chips/adxl355.cpp
  chip/chip_backend.cpp
  can/can_frame.cpp
  can/epoch_assembler.cpp
  can/can_socket.cpp
  can/can_backend.cpp
  candump/candump.cpp
  timing/timing_stats.cpp)
target_link_libraries(gfimu_hal PUBLIC gfimu_hal_config gfimu_base PRIVATE PkgConfig::GPIODCXX spdlog::spdlog gfimu_warnings)
if(GFIMU_GPIOD_API EQUAL 2)
  set_source_files_properties(${gfimu_gpiod_edges} PROPERTIES COMPILE_DEFINITIONS GFIMU_GPIOD_V2)
endif()
