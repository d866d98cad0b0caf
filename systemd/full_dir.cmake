# gfimu_full_dir(OUT DIR SYSCONF): DIR under the install-time prefix, by GNUInstallDirs'
# rules (prefix / or /usr: /etc; /opt/NAME: /etc/opt/NAME; otherwise PREFIX/etc for a
# SYSCONF folder). Included by install-configs.cmake and install-unit.cmake.
function(gfimu_full_dir out dir sysconf)
  string(REGEX REPLACE "/+$" "" prefix "${CMAKE_INSTALL_PREFIX}")
  if(IS_ABSOLUTE "${dir}")
    set(full "${dir}")
  elseif(sysconf AND (prefix STREQUAL "" OR prefix STREQUAL "/usr"))
    set(full "/${dir}")
  elseif(sysconf AND prefix MATCHES "^/opt/")
    set(full "/${dir}${prefix}")
  else()
    set(full "${prefix}/${dir}")
  endif()
  set(${out} "${full}" PARENT_SCOPE)
endfunction()
