# Debian arm64 cross build (cmake/debian-cross.cmake).
#   usage: cmake -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-arm64.cmake ...   (scripts/cross.sh arm64)
set(GFIMU_CROSS_TRIPLET aarch64-linux-gnu)
set(GFIMU_CROSS_PROCESSOR aarch64)
set(GFIMU_CROSS_QEMU /usr/bin/qemu-aarch64)
include(${CMAKE_CURRENT_LIST_DIR}/debian-cross.cmake)
