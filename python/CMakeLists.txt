# The Python client package (python/gfimu, standard library only), installed with the
# tools component where Debian's system python3 finds it: PREFIX/lib/python3/dist-packages
# (not LIBDIR: that is multiarch on Debian, and Python's path has no arch in it).
set(GFIMU_PYTHON_DIR "lib/python3/dist-packages" CACHE STRING
    "Where the gfimu Python package is installed, relative to the prefix (or absolute)")
# With it the dashboard's page (gfimu/web: html, js, css).
install(DIRECTORY gfimu DESTINATION ${GFIMU_PYTHON_DIR} COMPONENT tools
        FILES_MATCHING PATTERN "*.py" PATTERN "*.html" PATTERN "*.js" PATTERN "*.css"
        PATTERN "__pycache__" EXCLUDE)

# gfimu-plot and gfimu-web: thin mains over gfimu.plot and gfimu.web, in bin with the
# other tools, and gfimu-web.service (systemd/gfimu-web.service.in: configured here for
# the build tree, read by ctest systemd.unit, and for the install prefix:
# gfimu_install_unit) in GFIMU_SYSTEMD_UNIT_DIR.
set(gfimu_python_programs gfimu-plot gfimu-web)
install(PROGRAMS bin/gfimu-plot bin/gfimu-web DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT tools)
gfimu_install_unit(gfimu-web.service tools)

# Their man pages from --help (help2man, as gfimu_man_page in src/CMakeLists.txt does for
# the C++ programs), run by Debian's python3 on the source tree; --help imports no
# matplotlib.
if(GFIMU_MAN_PAGES)
  if(EXISTS /usr/bin/python3)
    set(gfimu_man_python /usr/bin/python3)
  else()
    find_package(Python3 REQUIRED COMPONENTS Interpreter)
    set(gfimu_man_python ${Python3_EXECUTABLE})
  endif()
  set(gfimu-plot_description "plot the estimates of gfimu from a CSV or a running gfimud")
  set(gfimu-web_description "serve a live browser dashboard of a running gfimud")
  file(GLOB gfimu_python_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/gfimu/*.py
       ${CMAKE_CURRENT_SOURCE_DIR}/gfimu/web/*.py)
  set(dir ${PROJECT_BINARY_DIR}/man)
  foreach(prog IN LISTS gfimu_python_programs)
    file(GENERATE OUTPUT ${dir}/run/${prog} CONTENT
      "#!/bin/sh\nPYTHONDONTWRITEBYTECODE=1 exec ${gfimu_man_python} \"${CMAKE_CURRENT_SOURCE_DIR}/bin/${prog}\" \"$@\"\n"
      FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
    add_custom_command(OUTPUT ${dir}/${prog}.1
      COMMAND ${HELP2MAN} --no-info --section=1 --name=${${prog}_description}
              --version-string=${PROJECT_VERSION} --source=gfimu --output=${dir}/${prog}.1 ${dir}/run/${prog}
      DEPENDS bin/${prog} ${gfimu_python_sources} VERBATIM)
    add_custom_target(${prog}-man ALL DEPENDS ${dir}/${prog}.1)
    install(FILES ${dir}/${prog}.1 DESTINATION ${CMAKE_INSTALL_MANDIR}/man1 COMPONENT tools)
  endforeach()
endif()
