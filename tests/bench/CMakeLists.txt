# gfimu-bench: Google Benchmark figures for the README (never timed unit tests). A
# developer's program, run from the build tree (scripts/bench.sh): not installed.
find_package(benchmark REQUIRED)
add_executable(gfimu-bench gfimu_bench.cpp)
target_link_libraries(gfimu-bench PRIVATE gfimu_offline gfimu_sim gfimu_daemon benchmark::benchmark gfimu_warnings)

# The benchmark's straightforward baseline UKF computes the same numbers as Ukf<12>.
add_executable(gfimu-bench-tests ../main.cpp test_baseline_ukf.cpp)
target_link_libraries(gfimu-bench-tests PRIVATE gfimu_estimation gfimu_sim Catch2::Catch2 gfimu_warnings)
catch_discover_tests(gfimu-bench-tests)

# gfimu-latency: the C++ watcher client of scripts/bench.sh.
add_executable(gfimu-latency gfimu_latency.cpp)
target_link_libraries(gfimu-latency PRIVATE gfimu_client gfimu_warnings)
