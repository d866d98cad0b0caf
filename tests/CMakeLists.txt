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
target_link_libraries(gfimu-tests PRIVATE gfimu_offline gfimu_sim Catch2::Catch2)
catch_discover_tests(gfimu-tests)

# The CLI end to end on short simulated logs.
add_test(NAME cli.end_to_end
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/end_to_end.sh $<TARGET_FILE_DIR:gfimu-replay> ${CMAKE_SOURCE_DIR}/config/paper-unit.yaml)
set_tests_properties(cli.end_to_end PROPERTIES LABELS cli)
# gfimu-replay --smooth: the filter's rows, a lower error against the simulator's truth.
add_test(NAME cli.smooth
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/smooth.sh $<TARGET_FILE_DIR:gfimu-replay> ${CMAKE_SOURCE_DIR}/config/paper-unit.yaml)
set_tests_properties(cli.smooth PROPERTIES LABELS cli)
add_test(NAME cli.paper_golden
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/paper_golden.sh $<TARGET_FILE_DIR:gfimu-replay> ${CMAKE_SOURCE_DIR})
set_tests_properties(cli.paper_golden PROPERTIES LABELS cli)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/daemon/CMakeLists.txt)
  add_subdirectory(daemon)
endif()

add_subdirectory(hal)
add_subdirectory(kernel)
add_subdirectory(bench)

# Fuzz targets; without GFIMU_FUZZ, ctest replays their corpora (label fuzz).
add_subdirectory(fuzz)

# The systemd unit's hardening and restart policy, read by systemd-analyze.
add_test(NAME systemd.unit COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/systemd/check_unit.sh ${CMAKE_SOURCE_DIR})
set_tests_properties(systemd.unit PROPERTIES LABELS systemd)
