"""The gfimu release these modules belong to (CMake's project version).

The python tests check it against the build's PROJECT_VERSION, so the
two move together.
"""

RELEASE = "0.1.0"
