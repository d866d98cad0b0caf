// Builds the configured backend (backend.type) from a validated Config.
// Errors: BackendError / std::system_error naming the device, interface or file.
#pragma once

#include "hal/backend.hpp"
#include "io/config.hpp"

#include <memory>

namespace hal {

std::unique_ptr<Backend> make_backend(const gfimu::Config& cfg);

}  // namespace hal
