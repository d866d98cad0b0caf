# Daemon tests: Catch2 unit tests of the lock-free structures and the protocol, and
# end-to-end tests that start the real gfimud (label "daemon"; no root, no hardware).
find_package(Catch2 2.13 REQUIRED)
include(Catch)

add_executable(gfimu-daemon-tests main.cpp test_spsc_queue.cpp test_seqlock.cpp test_protocol.cpp test_reload.cpp test_replay_backend.cpp test_shm.cpp
  test_output_buffer.cpp test_raw.cpp test_recorder.cpp)
target_link_libraries(gfimu-daemon-tests PRIVATE gfimu_daemon Catch2::Catch2 gfimu_warnings)
catch_discover_tests(gfimu-daemon-tests TEST_PREFIX "daemon.unit: ")

find_package(Python3 REQUIRED COMPONENTS Interpreter)
# GFIMU_TEST_DAEMON_DIR, GFIMU_TEST_TOOLS_DIR: the programs' folders, or that of their
# runner wrappers (tests/CMakeLists.txt, GFIMU_TEST_RUNNER). The interpreter by its path:
# as the target Python3::Interpreter, a cross build would start it under the emulator.
set(e2e_args
  --bin ${GFIMU_TEST_DAEMON_DIR}
  --tools ${GFIMU_TEST_TOOLS_DIR}
  --plan ${CMAKE_CURRENT_SOURCE_DIR}/../../config/paper-unit.yaml)
foreach(t replay_matches_offline requests backend_end_and_loop decimated_watch many_clients sighup_reload
          signals_exit_clean no_nan_published recording recording_full_disk systemd_integration
          realtime_fallback backend_stall fault_events recording_dir_removed client_storms socket_permissions
          smoothed_state realtime_cpu realtime_priority shm_watch idle_socket_thread slow_watcher
          # socket server limits
          idle_clients fd_limit empty_line_flood output_bound socket_takeover socket_appears_listening
          # shared memory
          shm_wakeup_per_client
          # hardware faults
          replay_time_jump candump_no_usable_frame
          # recording, reload and output
          recording_resumes_after_full_disk
          recording_offsets
          recording_symlink_refused
          status_bad_log_bounded
          sighup_not_applied
          output_folder_fsync
          # protocol 1.4
          raw_watch state_t_real
          # gfimuctl calibrate
          guided_calibration)
  add_test(NAME daemon.e2e.${t} COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/e2e.py ${e2e_args} ${t})
  set_tests_properties(daemon.e2e.${t} PROPERTIES LABELS daemon TIMEOUT 120)
endforeach()
