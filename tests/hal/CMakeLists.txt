# hal tier 1: unit tests with fakes at the interfaces (register emulator, socketpair).
add_executable(gfimu-hal-tests ../main.cpp test_adxl355.cpp test_can.cpp test_hal_config.cpp test_data_ready.cpp
  test_timing.cpp)
target_link_libraries(gfimu-hal-tests PRIVATE gfimu_hal gfimu_io gfimu_sim Catch2::Catch2 spdlog::spdlog gfimu_warnings)
catch_discover_tests(gfimu-hal-tests PROPERTIES LABELS hal)
target_compile_definitions(gfimu-hal-tests PRIVATE GFIMU_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

# Runs inside the QEMU guest of the kernel tier (tests/kernel/), against real drivers.
add_executable(gfimu-hal-kernel-checks ../main.cpp kernel_checks.cpp)
target_link_libraries(gfimu-hal-kernel-checks PRIVATE gfimu_hal gfimu_daemon Catch2::Catch2 gfimu_warnings)
