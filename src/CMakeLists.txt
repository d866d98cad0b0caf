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
  estimation/calibration.cpp estimation/orientation.cpp estimation/smoother.cpp)
target_link_libraries(gfimu_estimation PUBLIC gfimu_model PRIVATE gfimu_warnings)

# io parses the config's backend section into hal's configuration types (hal/config.hpp),
# a header only: io does not link hal.
add_library(gfimu_io io/config.cpp io/config_writer.cpp io/log_csv.cpp io/atomic_file.cpp)
target_link_libraries(gfimu_io PUBLIC gfimu_base gfimu_estimation gfimu_hal_config yaml-cpp PRIVATE gfimu_warnings)

add_library(gfimu_sim sim/sim.cpp)
target_link_libraries(gfimu_sim PUBLIC gfimu_model PRIVATE gfimu_warnings)

add_library(gfimu_offline offline/offline.cpp)
target_link_libraries(gfimu_offline PUBLIC gfimu_io PRIVATE gfimu_warnings)

# Tools: thin mains.
foreach(tool replay calibrate sim)
  add_executable(gfimu-${tool} tools/gfimu_${tool}.cpp)
  target_link_libraries(gfimu-${tool} PRIVATE gfimu_offline gfimu_sim gfimu_warnings)
  install(TARGETS gfimu-${tool} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
endforeach()

# The daemon pipeline, the backend factory, gfimud and gfimuctl.
add_subdirectory(daemon)

# Simulated CAN nodes (needs hal's SocketCAN and the simulator).
add_executable(gfimu-cansim tools/gfimu_cansim.cpp)
target_link_libraries(gfimu-cansim PRIVATE gfimu_hal gfimu_io gfimu_sim gfimu_warnings)
install(TARGETS gfimu-cansim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
