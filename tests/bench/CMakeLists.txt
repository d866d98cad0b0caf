# gfimu-bench: Google Benchmark figures for the README (never timed unit tests).
find_package(benchmark REQUIRED)
add_executable(gfimu-bench gfimu_bench.cpp)
target_link_libraries(gfimu-bench PRIVATE gfimu_offline gfimu_sim benchmark::benchmark gfimu_warnings)
install(TARGETS gfimu-bench RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
