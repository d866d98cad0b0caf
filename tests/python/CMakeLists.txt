# The Python package (python/gfimu) against a real gfimud on a replayed log (labels
# "python" and, as it starts the daemon, "daemon", which the package build leaves out as
# it does the daemon's end-to-end tests). Debian's python3 by default, the interpreter
# the installed package serves;
# the package from the source tree (PYTHONPATH), the daemon's start-up from e2e.py.
if(EXISTS /usr/bin/python3)
  set(gfimu_python_default /usr/bin/python3)
else()
  find_package(Python3 REQUIRED COMPONENTS Interpreter)
  set(gfimu_python_default ${Python3_EXECUTABLE})
endif()
set(GFIMU_TEST_PYTHON "${gfimu_python_default}" CACHE FILEPATH
    "Python interpreter of the python test tier (tests/python)")
add_test(NAME python.client
  COMMAND ${GFIMU_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/test_client.py
          --bin ${GFIMU_TEST_DAEMON_DIR} --tools ${GFIMU_TEST_TOOLS_DIR}
          --plan ${CMAKE_SOURCE_DIR}/config/paper-unit.yaml)
set_tests_properties(python.client PROPERTIES LABELS "python;daemon" TIMEOUT 180
                     ENVIRONMENT "PYTHONPATH=${CMAKE_SOURCE_DIR}/python;PYTHONDONTWRITEBYTECODE=1")

# gfimu-plot (python/gfimu/plot.py) from gfimu-replay's estimates of the sample log and
# live from gfimud replaying it (so also label "daemon"); matplotlib must be there.
add_test(NAME python.plot
  COMMAND ${GFIMU_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/test_plot.py
          --bin ${GFIMU_TEST_DAEMON_DIR} --tools ${GFIMU_TEST_TOOLS_DIR}
          --plan ${CMAKE_SOURCE_DIR}/tests/data/sample-unit.yaml
          --log ${CMAKE_SOURCE_DIR}/tests/data/sample-table.csv
          --plot ${CMAKE_SOURCE_DIR}/python/bin/gfimu-plot --release ${PROJECT_VERSION}
          --python ${GFIMU_TEST_PYTHON})
# gfimu-web (python/gfimu/web) on gfimud replaying the sample log, loaded by headless
# Chromium (which must be there: scripts/setup-deps.sh test).
add_test(NAME web.dashboard
  COMMAND ${GFIMU_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/test_web.py
          --bin ${GFIMU_TEST_DAEMON_DIR} --tools ${GFIMU_TEST_TOOLS_DIR}
          --plan ${CMAKE_SOURCE_DIR}/tests/data/sample-unit.yaml
          --log ${CMAKE_SOURCE_DIR}/tests/data/sample-table.csv
          --web ${CMAKE_SOURCE_DIR}/python/bin/gfimu-web --python ${GFIMU_TEST_PYTHON})
set_tests_properties(python.plot PROPERTIES LABELS "python;daemon" TIMEOUT 180)
set_tests_properties(web.dashboard PROPERTIES LABELS "web;daemon" TIMEOUT 240)
set_tests_properties(python.plot web.dashboard PROPERTIES
                     ENVIRONMENT "PYTHONPATH=${CMAKE_SOURCE_DIR}/python;PYTHONDONTWRITEBYTECODE=1")
