cmake_minimum_required(VERSION 3.25)
project(gfimu VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
# compile_commands.json in the build folder, for clang-tidy (ctest lint.tidy).
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# No fused multiply-add contraction on any target, whatever the compiler's default for the
# architecture (GCC and Clang contract by default where
# the target has FMA, as every aarch64 has): results then depend only
# on the code, not on the build machine, and the tests' tolerances hold on every target.
add_compile_options(-ffp-contract=off)
# 64-bit file offsets on 32-bit targets too (armhf): logs and recordings may pass 2 GiB.
add_compile_definitions(_FILE_OFFSET_BITS=64)
# The scalar paths that targets without SSE2 or unsigned __int128 (32-bit ARM) take,
# forced on any host so that they are built and tested natively too (docs/cross.md).
option(GFIMU_PORTABLE "Build the portable paths (no SSE2 intrinsics, no unsigned __int128)" OFF)
if(GFIMU_PORTABLE)
  add_compile_definitions(GFIMU_PORTABLE)
endif()

include(GNUInstallDirs)
include(CTest)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)
find_package(Threads REQUIRED)
find_package(PkgConfig REQUIRED)

# Warnings for our own targets only.
add_library(gfimu_warnings INTERFACE)
target_compile_options(gfimu_warnings INTERFACE -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion $<$<CXX_COMPILER_ID:GNU>:-Wno-restrict>)
option(GFIMU_WERROR "Make the warnings of our own targets errors (CI: the werror preset, scripts/test.sh)" OFF)
if(GFIMU_WERROR)
  target_compile_options(gfimu_warnings INTERFACE -Werror)
endif()

# gfimu_install_script(SCRIPT COMPONENT [NAME VALUE]...): systemd/SCRIPT run at install
# time, with the configured folders (GFIMU_SOURCE_DIR, GFIMU_BINARY_DIR, GFIMU_BINDIR,
# GFIMU_SYSCONFDIR, GFIMU_DOCDIR, GFIMU_UNIT_DIR) and each NAME set, so that it can
# place files by the prefix that `cmake --install --prefix` gives (systemd/full_dir.cmake).
function(gfimu_install_script script component)
  set(vars GFIMU_SOURCE_DIR "${PROJECT_SOURCE_DIR}" GFIMU_BINARY_DIR "${PROJECT_BINARY_DIR}"
    GFIMU_BINDIR "${CMAKE_INSTALL_BINDIR}" GFIMU_SYSCONFDIR "${CMAKE_INSTALL_SYSCONFDIR}"
    GFIMU_DOCDIR "${CMAKE_INSTALL_DOCDIR}" GFIMU_UNIT_DIR "${GFIMU_SYSTEMD_UNIT_DIR}" ${ARGN})
  set(code "")
  while(vars)
    list(POP_FRONT vars name value)
    string(APPEND code "set(${name} [[${value}]])\n")
  endwhile()
  install(CODE "${code}include([[${PROJECT_SOURCE_DIR}/systemd/${script}]])" COMPONENT ${component})
endfunction()

# gfimu_install_unit(UNIT COMPONENT): systemd/UNIT.in configured for the configured prefix
# (the build tree's copy, which the unit tests read) and again at install time for the
# prefix that `cmake --install --prefix` gives (systemd/install-unit.cmake).
function(gfimu_install_unit unit component)
  configure_file(${PROJECT_SOURCE_DIR}/systemd/${unit}.in ${PROJECT_BINARY_DIR}/systemd/${unit} @ONLY)
  gfimu_install_script(install-unit.cmake ${component} GFIMU_UNIT ${unit})
endfunction()

add_subdirectory(src)
add_subdirectory(hal)
add_subdirectory(python)

if(BUILD_TESTING)
  add_subdirectory(tests)
endif()

# Installed: components daemon (gfimud, gfimuctl, the configs in SYSCONFDIR/gfimu, the
# systemd, sysusers, tmpfiles and udev files, the documents; src/daemon/CMakeLists.txt)
# and tools (gfimu-replay, gfimu-calibrate, gfimu-sim, gfimu-cansim; src/CMakeLists.txt;
# the Python package gfimu in lib/python3/dist-packages, python/CMakeLists.txt).
