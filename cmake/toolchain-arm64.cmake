# Debian arm64 cross build (crossbuild-essential-arm64) in the root of scripts/dev/cross-root.sh:
# the arm64 libraries are multiarch packages under /usr/lib/aarch64-linux-gnu, so no sysroot.
#   usage: cmake -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-arm64.cmake ...   (scripts/cross.sh arm64)
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR aarch64)
set(CMAKE_LIBRARY_ARCHITECTURE aarch64-linux-gnu)
set(CMAKE_C_COMPILER aarch64-linux-gnu-gcc)
set(CMAKE_CXX_COMPILER aarch64-linux-gnu-g++)
# pkgconf's triplet wrapper searches the arm64 multiarch folders only.
set(PKG_CONFIG_EXECUTABLE aarch64-linux-gnu-pkg-config CACHE FILEPATH "pkg-config for arm64")
# Test programs (ctest, Catch2's test discovery) run under qemu-user; -L / because the root's
# arm64 loader and libraries are in their multiarch places.
set(CMAKE_CROSSCOMPILING_EMULATOR /usr/bin/qemu-aarch64 -L /)
# Build tools are the root's own (amd64); libraries, headers and CMake packages come from
# the arm64 multiarch folders and the architecture-independent ones.
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
