# Libraries, one per module (see ../shared/DESIGN.md): model <- estimation <- io <- offline.
add_library(gfimu_model model/model.cpp)
target_include_directories(gfimu_model PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(gfimu_model PUBLIC Eigen3::Eigen PRIVATE gfimu_warnings)

add_library(gfimu_estimation estimation/ukf.cpp estimation/estimator.cpp estimation/sensor_health.cpp
  estimation/calibration.cpp estimation/orientation.cpp estimation/smoother.cpp)
target_link_libraries(gfimu_estimation PUBLIC gfimu_model PRIVATE gfimu_warnings)
# No fused multiply-add, even where a build's flags allow it (-march=native): the update's
# AVX kernels and the generic code must round alike (ukf.cpp), and results must not depend
# on the build machine. The default flags have no FMA, so this changes nothing there.
target_compile_options(gfimu_estimation PRIVATE -ffp-contract=off)
# GCC leaves many of Eigen's small fixed-size assignment loops as calls at its default
# limits; inlining them into the filter saves 8 % of the step's instructions with the
# same results (docs/performance.md, "Both replay threads, session 8").
target_compile_options(gfimu_estimation PRIVATE
  "$<$<CXX_COMPILER_ID:GNU>:--param=max-inline-insns-auto=400;--param=inline-unit-growth=400;--param=large-function-growth=400>")

add_library(gfimu_io io/config.cpp io/config_writer.cpp io/log_csv.cpp io/atomic_file.cpp io/shortest.cpp)
target_link_libraries(gfimu_io PUBLIC gfimu_estimation yaml-cpp PRIVATE gfimu_warnings)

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

# The daemon pipeline, gfimud and gfimuctl (the daemon issue).
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/daemon/CMakeLists.txt)
  add_subdirectory(daemon)
endif()

# Simulated CAN nodes (needs hal's SocketCAN and the simulator).
add_executable(gfimu-cansim tools/gfimu_cansim.cpp)
target_link_libraries(gfimu-cansim PRIVATE gfimu_hal gfimu_sim gfimu_warnings)
install(TARGETS gfimu-cansim RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
