// libFuzzer target: the config loader, YAML text to a validated Config (parse_config and
// the Model build). Contract: a Config or ConfigError; nothing else escapes.
#include "estimation/estimator.hpp"
#include "io/config.hpp"

#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const gfimu::Config cfg = gfimu::parse_config(text, "fuzz.yaml");
    (void)gfimu::sensor_names(cfg);
    // What gfimud does next: the Model, an estimator, and a first step must stay finite.
    const gfimu::Model model = gfimu::build_model(cfg);
    auto est = gfimu::make_estimator(model, cfg.filter);
    std::vector<double> y(static_cast<std::size_t>(model.size()), 9.81);
    for (int k = 0; k < 3; ++k) {
      const gfimu::State s = est->step(0.01 * k, y);
      if (!s.x.allFinite() || !s.std.allFinite()) __builtin_trap();
    }
  } catch (const gfimu::ConfigError&) {
  }
  return 0;
}
