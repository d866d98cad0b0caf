// Builds the configured backend (backend.type) from a validated Config: the one place
// where the config's sensor list and hal's backends meet.
// Errors: hal::BackendError / std::system_error naming the device, interface or file.
#pragma once

#include "hal/backend.hpp"
#include "io/config.hpp"

#include <memory>

namespace gfimu::daemon {

std::unique_ptr<hal::Backend> make_backend(const Config& cfg);

}  // namespace gfimu::daemon
