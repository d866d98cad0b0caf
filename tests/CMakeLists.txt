find_package(Catch2 2.13 REQUIRED)
include(Catch)

# The shell and Python tiers start the project's programs from the folders that ctest
# passes them. GFIMU_TEST_RUNNER, a command prefix (a CMake list), runs those programs
# through an emulator: a cross build defaults it to CMAKE_CROSSCOMPILING_EMULATOR (qemu-user,
# which works whether or not binfmt_misc knows the architecture). The tests then get a
# folder of wrappers, `exec RUNNER PROGRAM "$@"`, in place of the programs' own folders;
# exec keeps the program's pid, which signals and socket activation (LISTEN_PID) rely on.
if(CMAKE_CROSSCOMPILING AND CMAKE_CROSSCOMPILING_EMULATOR)
  set(gfimu_runner_default "${CMAKE_CROSSCOMPILING_EMULATOR}")
else()
  set(gfimu_runner_default "")
endif()
set(GFIMU_TEST_RUNNER "${gfimu_runner_default}" CACHE STRING
    "Command prefix (list) that the shell and Python tests start the project's programs with; empty: run them directly")
if(GFIMU_TEST_RUNNER)
  set(runner_words "")
  foreach(word IN LISTS GFIMU_TEST_RUNNER)
    string(REPLACE "'" "'\\''" word "${word}")
    string(APPEND runner_words "'${word}' ")
  endforeach()
  set(GFIMU_TEST_BIN_DIR ${CMAKE_BINARY_DIR}/test-runner)
  set(runner_programs gfimu-sim gfimu-calibrate gfimu-replay gfimud gfimuctl)
  if(GFIMU_MQTT)
    list(APPEND runner_programs gfimu-mqtt)
  endif()
  foreach(program IN LISTS runner_programs)
    file(GENERATE OUTPUT ${GFIMU_TEST_BIN_DIR}/${program}
         CONTENT "#!/bin/sh\nexec ${runner_words}'$<TARGET_FILE:${program}>' \"$@\"\n"
         FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
  endforeach()
  set(GFIMU_TEST_TOOLS_DIR ${GFIMU_TEST_BIN_DIR})
  set(GFIMU_TEST_DAEMON_DIR ${GFIMU_TEST_BIN_DIR})
  set(GFIMU_TEST_BRIDGE_DIR ${GFIMU_TEST_BIN_DIR})
else()
  set(GFIMU_TEST_TOOLS_DIR $<TARGET_FILE_DIR:gfimu-replay>)
  set(GFIMU_TEST_DAEMON_DIR $<TARGET_FILE_DIR:gfimud>)
  if(GFIMU_MQTT)
    set(GFIMU_TEST_BRIDGE_DIR $<TARGET_FILE_DIR:gfimu-mqtt>)
  endif()
endif()

# Core unit tests (model, UKF, calibration, io, CLI).
add_executable(gfimu-tests
  main.cpp
  test_model.cpp
  test_ukf.cpp
  test_calibration.cpp
  test_field_calibration.cpp
  test_calibration_guide.cpp
  test_io.cpp
  test_orientation.cpp
  test_sign.cpp
  test_health.cpp
  test_smoother.cpp
  test_shortest.cpp
  test_aligner.cpp
  test_still.cpp)
target_link_libraries(gfimu-tests PRIVATE gfimu_offline gfimu_sim Catch2::Catch2 gfimu_warnings)
catch_discover_tests(gfimu-tests)

# The CLI end to end on short simulated logs.
add_test(NAME cli.end_to_end
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/end_to_end.sh ${GFIMU_TEST_TOOLS_DIR} ${CMAKE_SOURCE_DIR}/config/paper-unit.yaml)
set_tests_properties(cli.end_to_end PROPERTIES LABELS cli)
# gfimu-replay --smooth: the filter's rows, a lower error against the simulator's truth.
add_test(NAME cli.smooth
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/smooth.sh ${GFIMU_TEST_TOOLS_DIR} ${CMAKE_SOURCE_DIR}/config/paper-unit.yaml)
set_tests_properties(cli.smooth PROPERTIES LABELS cli)
# gfimu-sim --skew and the alignment of the sensors' sample instants (delay:, delay_ columns).
add_test(NAME cli.skew
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/skew.sh ${GFIMU_TEST_TOOLS_DIR} ${CMAKE_SOURCE_DIR}/config/paper-unit.yaml)
set_tests_properties(cli.skew PROPERTIES LABELS cli)
# gfimu-calibrate --method static and --method gyro on gfimu-sim's poses and gyro logs.
add_test(NAME cli.field_calibration
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/field_calibration.sh ${GFIMU_TEST_TOOLS_DIR} ${CMAKE_SOURCE_DIR}/config/paper-unit.yaml)
set_tests_properties(cli.field_calibration PROPERTIES LABELS cli)
add_test(NAME cli.paper_reference
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/cli/paper_reference.sh ${GFIMU_TEST_TOOLS_DIR} ${CMAKE_SOURCE_DIR})
set_tests_properties(cli.paper_reference PROPERTIES LABELS cli)

add_subdirectory(daemon)
# The MQTT bridge gfimu-mqtt (labels mqtt, daemon), when it is built (GFIMU_MQTT).
if(GFIMU_MQTT)
  add_subdirectory(bridge)
endif()
# The Python client package (python/gfimu) against a real gfimud (label python).
add_subdirectory(python)

add_subdirectory(hal)
add_subdirectory(kernel)
add_subdirectory(bench)

# Fuzz targets; without GFIMU_FUZZ, ctest replays their corpora (label fuzz).
add_subdirectory(fuzz)

# The systemd unit's hardening and restart policy, read by systemd-analyze.
add_test(NAME systemd.unit COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/systemd/check_unit.sh ${CMAKE_SOURCE_DIR})
set_tests_properties(systemd.unit PROPERTIES LABELS systemd)

# The Raspberry Pi and BeagleBone device-tree overlays (config/overlays), compiled by dtc.
add_test(NAME hardware.overlays COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/hardware/check_overlays.sh ${CMAKE_SOURCE_DIR})
set_tests_properties(hardware.overlays PROPERTIES LABELS hardware)

# .clang-format and .clang-tidy over the project's C++ sources. lint.tidy takes two CPUs
# (LINT_JOBS) and this build's compile commands.
add_test(NAME lint.format COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/lint/check_format.sh ${CMAKE_SOURCE_DIR})
add_test(NAME lint.tidy COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/lint/check_tidy.sh ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR})
add_test(NAME lint.tree COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/lint/check_tree.sh ${CMAKE_SOURCE_DIR})
set_tests_properties(lint.format lint.tidy lint.tree PROPERTIES LABELS lint)
set_tests_properties(lint.tidy PROPERTIES PROCESSORS 2 TIMEOUT 900)

# Installation: cmake --install of the daemon and tools components into staging trees,
# prefix /usr and /usr/local (FHS paths, the configured unit, no gfimu-bench). Skipped
# (77) when the man pages are not built (no help2man), after every other check.
add_test(NAME install.tree
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/install/check_install.sh ${CMAKE_BINARY_DIR} ${GFIMU_MAN_PAGES}
          ${GFIMU_SYSTEMD_UNIT_DIR} ${GFIMU_UDEV_RULES_DIR} ${CMAKE_INSTALL_SYSCONFDIR})
set_tests_properties(install.tree PROPERTIES LABELS install SKIP_RETURN_CODE 77 TIMEOUT 120)
# systemd.unit reads the unit as configured from systemd/gfimud.service.in.
set_tests_properties(systemd.unit PROPERTIES ENVIRONMENT GFIMU_UNIT=${CMAKE_BINARY_DIR}/systemd/gfimud.service)
