# Debian armhf cross build (crossbuild-essential-armhf) in the root of scripts/dev/cross-root.sh:
# the armhf libraries are multiarch packages under /usr/lib/arm-linux-gnueabihf, so no sysroot.
#   usage: cmake -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-armhf.cmake ...   (scripts/cross.sh armhf)
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR arm)
set(CMAKE_LIBRARY_ARCHITECTURE arm-linux-gnueabihf)
set(CMAKE_C_COMPILER arm-linux-gnueabihf-gcc)
set(CMAKE_CXX_COMPILER arm-linux-gnueabihf-g++)
# pkgconf's triplet wrapper searches the armhf multiarch folders only.
set(PKG_CONFIG_EXECUTABLE arm-linux-gnueabihf-pkg-config CACHE FILEPATH "pkg-config for armhf")
# Test programs (ctest, Catch2's test discovery) run under qemu-user; -L / because the root's
# armhf loader and libraries are in their multiarch places.
set(CMAKE_CROSSCOMPILING_EMULATOR /usr/bin/qemu-arm -L /)
# Build tools are the root's own (amd64); libraries, headers and CMake packages come from
# the armhf multiarch folders and the architecture-independent ones.
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
