# The daemon pipeline (queue, estimation thread, state board, recorder), the socket
# server and protocol, the backend factory (config -> hal backend, and the replay of the
# core log format), and the gfimud / gfimuctl executables (thin mains).
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)

# What a client of gfimud links (gfimuctl, gfimu-mqtt, the benchmarks): the connection and
# the shared-memory view, the JSON pieces, the release string; no backend, no estimator.
add_library(gfimu_client client.cpp shm.cpp json.cpp release.cpp)
target_link_libraries(gfimu_client PUBLIC gfimu_io PRIVATE gfimu_warnings)
target_compile_definitions(gfimu_client PRIVATE GFIMU_RELEASE="${PROJECT_VERSION}")

add_library(gfimu_daemon
  backend_factory.cpp
  replay_backend.cpp
  protocol.cpp
  engine.cpp
  reload.cpp
  pipeline.cpp
  recorder.cpp
  server.cpp
  daemon.cpp)
target_link_libraries(gfimu_daemon
  PUBLIC gfimu_client gfimu_io gfimu_hal Threads::Threads
  PRIVATE spdlog::spdlog PkgConfig::SYSTEMD gfimu_warnings)

add_executable(gfimud ../tools/gfimud.cpp)
target_link_libraries(gfimud PRIVATE gfimu_daemon gfimu_warnings)
add_executable(gfimuctl ../tools/gfimuctl.cpp ../tools/guided_recording.cpp)
target_link_libraries(gfimuctl PRIVATE gfimu_daemon gfimu_offline gfimu_warnings)
install(TARGETS gfimud RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT daemon)
install(TARGETS gfimuctl RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT tools)
gfimu_man_page(gfimud 8 "gfimu estimation daemon: body motion from single-axis accelerometers" daemon)
gfimu_man_page(gfimuctl 1 "query and stream the estimates of a running gfimud" tools)

# The daemon component: gfimud, the configs, the systemd units, the
# sysusers/tmpfiles snippets, the udev rules and the documents. Directories relative to
# the install prefix; each may be set absolute (debian/rules puts the units in
# /lib/systemd/system, where bookworm's dh_installsystemd looks).
set(GFIMU_SYSTEMD_UNIT_DIR "lib/systemd/system" CACHE STRING "Where gfimud.service and gfimud.socket are installed")
set(GFIMU_UDEV_RULES_DIR "lib/udev/rules.d" CACHE STRING "Where 60-gfimu.rules is installed")
set(sysd ${PROJECT_SOURCE_DIR}/systemd)
# gfimud.service names the installed gfimud and config, for the configured prefix and for
# the one `cmake --install --prefix` gives; systemd/install-configs.cmake installs the
# configs into /etc/gfimu (prefix /usr; PREFIX/etc otherwise).
gfimu_install_unit(gfimud.service daemon)
install(FILES ${sysd}/gfimud.socket DESTINATION ${GFIMU_SYSTEMD_UNIT_DIR} COMPONENT daemon)
gfimu_install_script(install-configs.cmake daemon
  GFIMU_CONFIGS "gfimu.yaml paper-unit.yaml spi-4x-adxl355.yaml i2c-4x-adxl355.yaml can-4-nodes.yaml")
install(FILES ${sysd}/gfimu.sysusers.conf DESTINATION lib/sysusers.d RENAME gfimu.conf COMPONENT daemon)
install(FILES ${sysd}/gfimu.tmpfiles.conf DESTINATION lib/tmpfiles.d RENAME gfimu.conf COMPONENT daemon)
install(FILES ${sysd}/60-gfimu.rules DESTINATION ${GFIMU_UDEV_RULES_DIR} COMPONENT daemon)
# The CAN drop-in is an example for the administrator to enable.
install(FILES ${sysd}/gfimud-can.conf ${PROJECT_SOURCE_DIR}/config/overlays/gfimu-rpi-spi0-4cs.dts
              ${PROJECT_SOURCE_DIR}/config/overlays/gfimu-bbb-spi0-4cs.dts
        DESTINATION ${CMAKE_INSTALL_DOCDIR}/examples COMPONENT daemon)
# README.md (gfimud.service's Documentation=) and the documents it links to.
install(FILES ${PROJECT_SOURCE_DIR}/README.md DESTINATION ${CMAKE_INSTALL_DOCDIR} COMPONENT daemon)
file(GLOB docs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/docs/*.md)
install(FILES ${docs} DESTINATION ${CMAKE_INSTALL_DOCDIR}/docs COMPONENT daemon)
