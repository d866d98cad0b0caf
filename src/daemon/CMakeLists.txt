# The daemon pipeline (queue, estimation thread, state board, recorder), the socket
# server and protocol, the backend factory (config -> hal backend, and the replay of the
# core log format), and the gfimud / gfimuctl executables (thin mains).
pkg_check_modules(SYSTEMD REQUIRED IMPORTED_TARGET libsystemd)

add_library(gfimu_daemon
  backend_factory.cpp
  replay_backend.cpp
  protocol.cpp
  engine.cpp
  reload.cpp
  pipeline.cpp
  shm.cpp
  recorder.cpp
  server.cpp
  client.cpp
  daemon.cpp)
target_link_libraries(gfimu_daemon
  PUBLIC gfimu_io gfimu_hal Threads::Threads
  PRIVATE spdlog::spdlog PkgConfig::SYSTEMD gfimu_warnings)
target_compile_definitions(gfimu_daemon PRIVATE GFIMU_RELEASE="${PROJECT_VERSION}")

add_executable(gfimud ../tools/gfimud.cpp)
target_link_libraries(gfimud PRIVATE gfimu_daemon gfimu_warnings)
add_executable(gfimuctl ../tools/gfimuctl.cpp)
target_link_libraries(gfimuctl PRIVATE gfimu_daemon gfimu_warnings)
install(TARGETS gfimud gfimuctl RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})

# systemd units and the user/runtime-directory snippets, relative to the prefix
# (prefix /usr gives /usr/lib/systemd/system, which Debian's merged /usr searches).
set(GFIMU_SYSTEMD_UNIT_DIR "lib/systemd/system" CACHE STRING "Where gfimud.service and gfimud.socket are installed")
set(sysd ${CMAKE_CURRENT_SOURCE_DIR}/../../systemd)
install(FILES ${sysd}/gfimud.service ${sysd}/gfimud.socket DESTINATION ${GFIMU_SYSTEMD_UNIT_DIR})
install(FILES ${sysd}/gfimu.sysusers.conf DESTINATION lib/sysusers.d RENAME gfimu.conf)
install(FILES ${sysd}/gfimu.tmpfiles.conf DESTINATION lib/tmpfiles.d RENAME gfimu.conf)
# The CAN drop-in and the udev rules are examples for the administrator to enable.
install(FILES ${sysd}/gfimud-can.conf ${sysd}/60-gfimu.rules DESTINATION ${CMAKE_INSTALL_DOCDIR}/examples)
