# gfimu-mqtt: a client of gfimud (daemon/client.hpp) that publishes to an MQTT broker
# with libmosquitto (Debian libmosquitto-dev). The network is here only: gfimud keeps to
# AF_UNIX. A library (the pure formatting in format.cpp, the run loop in bridge.cpp) that
# the tests link, under a thin main.
pkg_check_modules(MOSQUITTO REQUIRED IMPORTED_TARGET libmosquitto)

add_library(gfimu_bridge format.cpp bridge.cpp)
target_link_libraries(gfimu_bridge
  PUBLIC gfimu_client
  PRIVATE PkgConfig::MOSQUITTO spdlog::spdlog Threads::Threads gfimu_warnings)

add_executable(gfimu-mqtt ../tools/gfimu_mqtt.cpp)
target_link_libraries(gfimu-mqtt PRIVATE gfimu_bridge spdlog::spdlog gfimu_warnings)
install(TARGETS gfimu-mqtt RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT mqtt)
gfimu_man_page(gfimu-mqtt 1 "publish the estimates of a running gfimud to an MQTT broker" mqtt)

# gfimu-mqtt.service, for the build tree and the install prefix.
gfimu_install_unit(gfimu-mqtt.service mqtt)
