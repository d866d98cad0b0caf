find_package(Catch2 2.13 REQUIRED)
include(Catch)

# Core unit tests (model, UKF, calibration, io, CLI).
add_executable(gfimu-tests
  main.cpp
  test_model.cpp
  test_ukf.cpp
  test_calibration.cpp
  test_io.cpp
  test_orientation.cpp
  test_sign.cpp
  test_health.cpp
  test_smoother.cpp
  test_shortest.cpp)
target_link_libraries(gfimu-tests PRIVATE gfimu_offline gfimu_sim Catch2::Catch2 gfimu_warnings)
catch_discover_tests(gfimu-tests)

# The CLI end to end on short simulated logs.
add_test(NAME cli.end_to_end
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/end_to_end.sh $<TARGET_FILE_DIR:gfimu-replay> ${CMAKE_SOURCE_DIR}/config/paper-unit.yaml)
set_tests_properties(cli.end_to_end PROPERTIES LABELS cli)
# gfimu-replay --smooth: the filter's rows, a lower error against the simulator's truth.
add_test(NAME cli.smooth
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/smooth.sh $<TARGET_FILE_DIR:gfimu-replay> ${CMAKE_SOURCE_DIR}/config/paper-unit.yaml)
set_tests_properties(cli.smooth PROPERTIES LABELS cli)
add_test(NAME cli.paper_reference
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/paper_reference.sh $<TARGET_FILE_DIR:gfimu-replay> ${CMAKE_SOURCE_DIR})
set_tests_properties(cli.paper_reference PROPERTIES LABELS cli)

add_subdirectory(daemon)

add_subdirectory(hal)
add_subdirectory(kernel)
add_subdirectory(bench)

# Fuzz targets; without GFIMU_FUZZ, ctest replays their corpora (label fuzz).
add_subdirectory(fuzz)

# The systemd unit's hardening and restart policy, read by systemd-analyze.
add_test(NAME systemd.unit COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/systemd/check_unit.sh ${CMAKE_SOURCE_DIR})
set_tests_properties(systemd.unit PROPERTIES LABELS systemd)

# .clang-format and .clang-tidy over the project's C++ sources. lint.tidy takes two CPUs
# (LINT_JOBS) and this build's compile commands.
add_test(NAME lint.format COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/lint/check_format.sh ${CMAKE_SOURCE_DIR})
add_test(NAME lint.tidy COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/lint/check_tidy.sh ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR})
add_test(NAME lint.tree COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/lint/check_tree.sh ${CMAKE_SOURCE_DIR})
set_tests_properties(lint.format lint.tidy lint.tree PROPERTIES LABELS lint)
set_tests_properties(lint.tidy PROPERTIES PROCESSORS 2 TIMEOUT 900)
