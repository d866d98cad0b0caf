// RAII file descriptors and the errno-to-exception helper: the daemon uses hal's
// (hal/fd.hpp), so there is one of each in the project.
#pragma once

#include "hal/fd.hpp"

namespace gfimu::daemon {

using hal::Fd;
using hal::throw_errno;

}  // namespace gfimu::daemon
