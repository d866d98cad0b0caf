# Install-time part of gfimu_install_unit() (CMakeLists.txt), run by gfimu_install_script:
# the unit GFIMU_UNIT configured from systemd/GFIMU_UNIT.in with the paths of the
# install-time prefix (systemd/full_dir.cmake). gfimu_install_script sets GFIMU_SOURCE_DIR,
# GFIMU_BINARY_DIR, GFIMU_BINDIR, GFIMU_SYSCONFDIR, GFIMU_DOCDIR, GFIMU_UNIT_DIR.
include("${GFIMU_SOURCE_DIR}/systemd/full_dir.cmake")

gfimu_full_dir(CMAKE_INSTALL_FULL_BINDIR "${GFIMU_BINDIR}" FALSE)
gfimu_full_dir(CMAKE_INSTALL_FULL_SYSCONFDIR "${GFIMU_SYSCONFDIR}" TRUE)
gfimu_full_dir(CMAKE_INSTALL_FULL_DOCDIR "${GFIMU_DOCDIR}" FALSE)
gfimu_full_dir(gfimu_unit_dir "${GFIMU_UNIT_DIR}" FALSE)

# One configured unit per install prefix, so that two installs do not share one file.
string(MD5 gfimu_prefix_key "${CMAKE_INSTALL_PREFIX}")
set(gfimu_unit_out "${GFIMU_BINARY_DIR}/systemd/install-${gfimu_prefix_key}/${GFIMU_UNIT}")
configure_file("${GFIMU_SOURCE_DIR}/systemd/${GFIMU_UNIT}.in" "${gfimu_unit_out}" @ONLY)
file(INSTALL DESTINATION "${gfimu_unit_dir}" TYPE FILE FILES "${gfimu_unit_out}")
