# Tier 2: real kernel drivers (vcan, i2c-stub, gpio-sim, spidev) in a QEMU guest.
# One test boots the guest once and runs tests/kernel/guest/tests.txt inside it.
# GFIMU_SKIP_KERNEL_TESTS=1 skips it (reported as skipped, never as passed).
add_test(NAME kernel.guest
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run-guest.sh ${CMAKE_BINARY_DIR})
set_tests_properties(kernel.guest PROPERTIES
  LABELS kernel
  TIMEOUT 600
  RUN_SERIAL TRUE
  SKIP_RETURN_CODE 77)
