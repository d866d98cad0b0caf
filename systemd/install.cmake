# Install-time part of the daemon component (included by cmake_install.cmake): the
# configs and gfimud.service, whose paths follow the prefix given to `cmake --install
# --prefix`, not only the one configured. GNUInstallDirs' CMAKE_INSTALL_FULL_* are fixed
# when CMake configures; these are recomputed here by the same rules for the install-time
# CMAKE_INSTALL_PREFIX (prefix / or /usr: /etc; /opt/NAME: /etc/opt/NAME; otherwise
# PREFIX/etc).
#
# Set by the install(CODE) before it (src/daemon/CMakeLists.txt): GFIMU_SOURCE_DIR,
# GFIMU_BINARY_DIR, GFIMU_BINDIR, GFIMU_SYSCONFDIR, GFIMU_DOCDIR (as configured, relative
# or absolute), GFIMU_UNIT_DIR, GFIMU_CONFIGS (config file names).

# gfimu_full_dir(OUT DIR SYSCONF): DIR under the install-time prefix.
include("${GFIMU_SOURCE_DIR}/systemd/full_dir.cmake")

gfimu_full_dir(CMAKE_INSTALL_FULL_BINDIR "${GFIMU_BINDIR}" FALSE)
gfimu_full_dir(CMAKE_INSTALL_FULL_SYSCONFDIR "${GFIMU_SYSCONFDIR}" TRUE)
gfimu_full_dir(CMAKE_INSTALL_FULL_DOCDIR "${GFIMU_DOCDIR}" FALSE)
gfimu_full_dir(gfimu_unit_dir "${GFIMU_UNIT_DIR}" FALSE)

set(gfimu_configs)
foreach(name IN LISTS GFIMU_CONFIGS)
  list(APPEND gfimu_configs "${GFIMU_SOURCE_DIR}/config/${name}")
endforeach()
file(INSTALL DESTINATION "${CMAKE_INSTALL_FULL_SYSCONFDIR}/gfimu" TYPE FILE FILES ${gfimu_configs})

# One configured unit per install prefix, so that two installs do not share one file.
string(MD5 gfimu_prefix_key "${CMAKE_INSTALL_PREFIX}")
set(gfimu_unit_out "${GFIMU_BINARY_DIR}/systemd/install-${gfimu_prefix_key}/gfimud.service")
configure_file("${GFIMU_SOURCE_DIR}/systemd/gfimud.service.in" "${gfimu_unit_out}" @ONLY)
file(INSTALL DESTINATION "${gfimu_unit_dir}" TYPE FILE FILES
  "${gfimu_unit_out}" "${GFIMU_SOURCE_DIR}/systemd/gfimud.socket")
