# The MQTT bridge (gfimu-mqtt): Catch2 tests of its pure parts, and end-to-end tests
# against a real mosquitto broker on loopback fed by a real gfimud replaying a log
# (labels "mqtt;daemon": the package build leaves them out with the daemon's).
add_executable(gfimu-bridge-tests ../daemon/main.cpp test_format.cpp)
target_link_libraries(gfimu-bridge-tests PRIVATE gfimu_bridge Catch2::Catch2 gfimu_warnings)
catch_discover_tests(gfimu-bridge-tests TEST_PREFIX "mqtt.unit: ")

find_package(Python3 REQUIRED COMPONENTS Interpreter)
foreach(t publishes_daemon_values two_units broker_restart tls wrong_password status_and_will)
  add_test(NAME mqtt.e2e.${t}
    COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/mqtt_e2e.py
            --bin ${GFIMU_TEST_DAEMON_DIR} --tools ${GFIMU_TEST_TOOLS_DIR} --bridge ${GFIMU_TEST_BRIDGE_DIR}
            --plan ${CMAKE_SOURCE_DIR}/config/paper-unit.yaml ${t})
  set_tests_properties(mqtt.e2e.${t} PROPERTIES LABELS "mqtt;daemon" TIMEOUT 120)
endforeach()

# gfimu-mqtt.service: hardening, network families, restart policy (systemd-analyze).
add_test(NAME systemd.mqtt_unit
  COMMAND ${CMAKE_SOURCE_DIR}/tests/systemd/check_mqtt_unit.sh ${CMAKE_BINARY_DIR}/systemd/gfimu-mqtt.service)
set_tests_properties(systemd.mqtt_unit PROPERTIES LABELS "systemd;mqtt")
