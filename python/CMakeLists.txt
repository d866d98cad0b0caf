# The Python client package (python/gfimu, standard library only), installed with the
# tools component where Debian's system python3 finds it: PREFIX/lib/python3/dist-packages
# (not LIBDIR: that is multiarch on Debian, and Python's path has no arch in it).
set(GFIMU_PYTHON_DIR "lib/python3/dist-packages" CACHE STRING
    "Where the gfimu Python package is installed, relative to the prefix (or absolute)")
install(DIRECTORY gfimu DESTINATION ${GFIMU_PYTHON_DIR} COMPONENT tools
        FILES_MATCHING PATTERN "*.py"
        PATTERN "__pycache__" EXCLUDE)
