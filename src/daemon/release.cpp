#include "daemon/release.hpp"

namespace gfimu::daemon {

const char* release() { return GFIMU_RELEASE; }

}  // namespace gfimu::daemon
