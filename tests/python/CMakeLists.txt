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
