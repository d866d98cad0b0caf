# Install-time part of the daemon component (gfimu_install_script, CMakeLists.txt): the
# configs GFIMU_CONFIGS (file names in config/) into SYSCONFDIR/gfimu of the prefix given
# to `cmake --install --prefix`, not only the one configured. GNUInstallDirs'
# CMAKE_INSTALL_FULL_* are fixed when CMake configures; systemd/full_dir.cmake recomputes
# them by the same rules for the install-time CMAKE_INSTALL_PREFIX (prefix / or /usr: /etc;
# /opt/NAME: /etc/opt/NAME; otherwise PREFIX/etc).
include("${GFIMU_SOURCE_DIR}/systemd/full_dir.cmake")

gfimu_full_dir(gfimu_sysconf_dir "${GFIMU_SYSCONFDIR}" TRUE)
set(gfimu_configs)
separate_arguments(gfimu_names UNIX_COMMAND "${GFIMU_CONFIGS}")
foreach(name IN LISTS gfimu_names)
  list(APPEND gfimu_configs "${GFIMU_SOURCE_DIR}/config/${name}")
endforeach()
file(INSTALL DESTINATION "${gfimu_sysconf_dir}/gfimu" TYPE FILE FILES ${gfimu_configs})
