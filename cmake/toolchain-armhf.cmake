# Debian armhf cross build (cmake/debian-cross.cmake).
#   usage: cmake -DCMAKE_TOOLCHAIN_FILE=cmake/toolchain-armhf.cmake ...   (scripts/cross.sh armhf)
set(GFIMU_CROSS_TRIPLET arm-linux-gnueabihf)
set(GFIMU_CROSS_PROCESSOR arm)
set(GFIMU_CROSS_QEMU /usr/bin/qemu-arm)
include(${CMAKE_CURRENT_LIST_DIR}/debian-cross.cmake)
