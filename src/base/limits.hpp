// Compile-time limits shared by every layer (the estimator's fixed-capacity storage, the
// health bit masks, a hal Sample, the config loader). Plain constants, no dependencies.
#pragma once

namespace gfimu {

// Sensors a unit may have: storage is sized for it at compile time, so no step touches
// the heap, and the health checks keep one bit per sensor in a 64-bit mask.
inline constexpr int kMaxSensors = 64;

}  // namespace gfimu
