# Fuzz targets (libFuzzer entry points, one per parser at a trust boundary). With
# -DGFIMU_FUZZ=ON (clang, scripts/dev/fuzz.sh) they link libFuzzer; otherwise each is linked
# with replay_main.cpp and ctest replays its corpus (seeds plus every crash found, kept
# as regression inputs) under whatever build this is: default, asan or tsan.
option(GFIMU_FUZZ "Build the libFuzzer targets (needs clang)" OFF)

set(fuzz_lib_log_csv gfimu_io)
set(fuzz_lib_config gfimu_io)
set(fuzz_lib_protocol gfimu_daemon)
set(fuzz_lib_candump gfimu_hal)
set(fuzz_lib_can_frame gfimu_hal)
set(fuzz_lib_calibration gfimu_offline)

add_custom_target(gfimu-fuzz)
foreach(t log_csv config protocol candump can_frame calibration)
  if(GFIMU_FUZZ)
    add_executable(fuzz-${t} fuzz_${t}.cpp)
    target_link_options(fuzz-${t} PRIVATE -fsanitize=fuzzer)
  else()
    add_executable(fuzz-${t} fuzz_${t}.cpp replay_main.cpp)
    add_test(NAME fuzz.replay.${t} COMMAND fuzz-${t} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${t})
    set_tests_properties(fuzz.replay.${t} PROPERTIES LABELS fuzz)
  endif()
  target_link_libraries(fuzz-${t} PRIVATE ${fuzz_lib_${t}} gfimu_warnings)
  target_include_directories(fuzz-${t} PRIVATE ${CMAKE_SOURCE_DIR}/src ${CMAKE_CURRENT_SOURCE_DIR})
  add_dependencies(gfimu-fuzz fuzz-${t})
endforeach()
