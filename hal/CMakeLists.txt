# Sample backends (see ../shared/DESIGN.md): one interface (backend.hpp, sample.hpp), one
# folder per implementation. This issue adds replay; the hardware issue adds spidev,
# i2c-dev, SocketCAN and libgpiod backends next to it.
add_library(gfimu_hal replay/replay_backend.cpp)
# Included as "hal/...", like the src/ modules are included by folder.
target_include_directories(gfimu_hal PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/..)
# replay reads the core log format (io/log_csv.hpp).
target_link_libraries(gfimu_hal PUBLIC gfimu_io PRIVATE gfimu_warnings)
