// The release string of this build: VERSION's "release" and each program's --version.
#pragma once

namespace gfimu::daemon {

const char* release();

}  // namespace gfimu::daemon
