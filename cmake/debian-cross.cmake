# The part of a Debian cross build that every target shares (included by
# cmake/toolchain-ARCH.cmake, which sets GFIMU_CROSS_TRIPLET, GFIMU_CROSS_PROCESSOR and
# GFIMU_CROSS_QEMU). It runs in the root of scripts/dev/cross-root.sh, where the target's
# libraries are multiarch packages under /usr/lib/TRIPLET (crossbuild-essential-ARCH and the
# :ARCH -dev packages), so no sysroot is needed.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR ${GFIMU_CROSS_PROCESSOR})
set(CMAKE_LIBRARY_ARCHITECTURE ${GFIMU_CROSS_TRIPLET})
set(CMAKE_C_COMPILER ${GFIMU_CROSS_TRIPLET}-gcc)
set(CMAKE_CXX_COMPILER ${GFIMU_CROSS_TRIPLET}-g++)
# pkgconf's triplet wrapper searches the target's multiarch folders only.
set(PKG_CONFIG_EXECUTABLE ${GFIMU_CROSS_TRIPLET}-pkg-config CACHE FILEPATH "pkg-config for ${GFIMU_CROSS_TRIPLET}")
# Test programs (ctest, Catch2's test discovery) run under qemu-user; -L / because the
# root's target loader and libraries are in their multiarch places.
set(CMAKE_CROSSCOMPILING_EMULATOR ${GFIMU_CROSS_QEMU} -L /)
# Build tools are the root's own (amd64); libraries, headers and CMake packages come from
# the target's multiarch folders and the architecture-independent ones.
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
