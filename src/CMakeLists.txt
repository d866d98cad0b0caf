# Libraries, one per module; each depends only on those above it (docs/architecture.md).
# base: the file-descriptor owner, errno errors, number formatting and the compile-time
# limits (limits.hpp), for every layer.
add_library(gfimu_base base/shortest.cpp)
target_include_directories(gfimu_base PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(gfimu_base PRIVATE gfimu_warnings)

add_library(gfimu_model model/model.cpp)
target_include_directories(gfimu_model PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(gfimu_model PUBLIC gfimu_base Eigen3::Eigen PRIVATE gfimu_warnings)

add_library(gfimu_estimation estimation/ukf.cpp estimation/estimator.cpp estimation/sensor_health.cpp
  estimation/calibration.cpp estimation/field_calibration.cpp estimation/calibration_guide.cpp estimation/orientation.cpp estimation/smoother.cpp estimation/aligner.cpp
  estimation/still_detector.cpp)
target_link_libraries(gfimu_estimation PUBLIC gfimu_model PRIVATE gfimu_warnings)

# io parses the config's backend section into hal's configuration types (hal/config.hpp),
# a header only: io does not link hal.
add_library(gfimu_io io/config.cpp io/config_writer.cpp io/log_csv.cpp io/atomic_file.cpp)
target_link_libraries(gfimu_io PUBLIC gfimu_base gfimu_estimation gfimu_hal_config yaml-cpp PRIVATE gfimu_warnings)

add_library(gfimu_sim sim/sim.cpp)
target_link_libraries(gfimu_sim PUBLIC gfimu_model PRIVATE gfimu_warnings)

add_library(gfimu_offline offline/offline.cpp)
target_link_libraries(gfimu_offline PUBLIC gfimu_io PRIVATE gfimu_warnings)

# Man pages from each program's --help (help2man), installed with the program's component.
# A cross build runs the programs under CMAKE_CROSSCOMPILING_EMULATOR (e.g. qemu-aarch64).
find_program(HELP2MAN help2man)
if(HELP2MAN)
  set(man_default ON)
else()
  set(man_default OFF)
endif()
option(GFIMU_MAN_PAGES "Generate and install the man pages with help2man" ${man_default})
if(GFIMU_MAN_PAGES AND NOT HELP2MAN)
  message(FATAL_ERROR "GFIMU_MAN_PAGES is ON but help2man is not found (Debian package help2man)")
endif()
if(NOT GFIMU_MAN_PAGES)
  message(STATUS "help2man not found: no man pages (Debian package help2man)")
endif()
# gfimu_man_page(TARGET SECTION DESCRIPTION COMPONENT)
function(gfimu_man_page target section description component)
  if(NOT GFIMU_MAN_PAGES)
    return()
  endif()
  # help2man names the page after the program's file name, so it runs a wrapper of
  # that name, which adds the emulator of a cross build.
  set(dir ${PROJECT_BINARY_DIR}/man)
  string(REPLACE ";" " " emulator "${CMAKE_CROSSCOMPILING_EMULATOR}")
  file(GENERATE OUTPUT ${dir}/run/${target} CONTENT
    "#!/bin/sh\nexec ${emulator} \"$<TARGET_FILE:${target}>\" \"$@\"\n"
    FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
  set(page ${dir}/${target}.${section})
  add_custom_command(OUTPUT ${page}
    COMMAND ${HELP2MAN} --no-info --section=${section} --name=${description}
            --version-string=${PROJECT_VERSION} --source=gfimu --output=${page} ${dir}/run/${target}
    DEPENDS ${target} VERBATIM)
  add_custom_target(${target}-man ALL DEPENDS ${page})
  install(FILES ${page} DESTINATION ${CMAKE_INSTALL_MANDIR}/man${section} COMPONENT ${component})
endfunction()

# Tools: thin mains (component tools, with gfimuctl; gfimud is the daemon component).
foreach(tool replay calibrate sim)
  add_executable(gfimu-${tool} tools/gfimu_${tool}.cpp)
  target_link_libraries(gfimu-${tool} PRIVATE gfimu_offline gfimu_sim gfimu_warnings)
  install(TARGETS gfimu-${tool} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT tools)
endforeach()
gfimu_man_page(gfimu-replay 1 "run the gfimu estimator over a recorded log" tools)
gfimu_man_page(gfimu-calibrate 1 "estimate the calibration of a gfimu unit from a log with reference motion" tools)
gfimu_man_page(gfimu-sim 1 "simulate a gfimu accelerometer unit on a rotation table" tools)

# The daemon pipeline, the backend factory, gfimud and gfimuctl.
add_subdirectory(daemon)

# The MQTT bridge gfimu-mqtt, a client of the daemon (component mqtt); needs libmosquitto.
option(GFIMU_MQTT "Build the MQTT bridge gfimu-mqtt (needs libmosquitto-dev)" ON)
if(GFIMU_MQTT)
  add_subdirectory(bridge)
endif()

# Simulated CAN nodes (needs hal's SocketCAN and the simulator).
add_executable(gfimu-cansim tools/gfimu_cansim.cpp)
target_link_libraries(gfimu-cansim PRIVATE gfimu_hal gfimu_io gfimu_sim gfimu_warnings)
install(TARGETS gfimu-cansim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT tools)
gfimu_man_page(gfimu-cansim 1 "play simulated gfimu CAN sensor nodes on a SocketCAN interface" tools)
