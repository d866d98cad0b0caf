// SIGHUP reload: which changed keys a reload applies and which it names as not applied.
#include "daemon/reload.hpp"
#include "io/config.hpp"

#include <catch2/catch.hpp>

#include <string>
#include <vector>

using namespace gfimu;
using namespace gfimu::daemon;
using Keys = std::vector<std::string>;

namespace {
// Twelve sensors on four nodes, read by four ADXL355 on SPI; `backend` replaces the
// backend block, `extra` is appended.
std::string unit_yaml(const std::string& nodes, const std::string& extra = "") {
  std::string y = "sensors:\n";
  const char* pos[4] = {"[0.05, 0, 0]", "[-0.025, 0.0433, 0]", "[-0.025, -0.0433, 0]", "[0, 0, 0.05]"};
  const char* axis[3] = {"[1, 0, 0]", "[0, 1, 0]", "[0, 0, 1]"};
  for (int i = 0; i < 12; ++i) {
    y += "  - {name: S" + std::to_string(i + 1) + ", position: " + pos[i / 3] + ", axis: " + axis[i % 3] +
         ", noise_std: 0.05}\n";
  }
  y += "backend:\n  type: spi\n  rate: 1000\n  nodes:\n" + nodes;
  return y + extra;
}

const std::string kNodes =
    "    - {device: /dev/spidev0.0, axes: {x: S1, y: S2, z: S3}}\n"
    "    - {device: /dev/spidev0.1, axes: {x: S4, y: S5, z: S6}}\n"
    "    - {device: /dev/spidev0.2, axes: {x: S7, y: S8, z: S9}}\n"
    "    - {device: /dev/spidev0.3, axes: {x: S10, y: S11, z: S12}}\n";

Keys diff(const std::string& a, const std::string& b) {
  return keys_not_applied(parse_config(a, "a.yaml"), parse_config(b, "b.yaml"));
}

std::string replaced(std::string s, const std::string& from, const std::string& to) {
  const auto at = s.find(from);
  REQUIRE(at != std::string::npos);
  return s.replace(at, from.size(), to);
}
}  // namespace

TEST_CASE("reload: the calibration side applies, everything else that changed is named", "[daemon][reload]") {
  const std::string base = unit_yaml(kNodes);
  SECTION("the same file: nothing to report") { CHECK(diff(base, base).empty()); }
  SECTION("geometry, filter, health and smoothing are applied, so never named") {
    std::string next = replaced(base, "noise_std: 0.05}\n", "noise_std: 0.07}\n");
    next += "filter: {alpha: 0.5}\nhealth: {nis_limit: 30}\nsmoothing: {lag: 0.1}\n";
    CHECK(diff(base, next).empty());
  }
  SECTION("a chip axis's sensor or sign, a device, the rate: named by key") {
    CHECK(diff(base, replaced(base, "x: S4,", "x: -S4,")) == Keys{"backend.nodes[1].axes.x"});
    CHECK(diff(base, replaced(base, "y: S11, z: S12", "y: S12, z: S11")) ==
          Keys{"backend.nodes[3].axes.y", "backend.nodes[3].axes.z"});
    CHECK(diff(base, replaced(base, "spidev0.2", "spidev1.2")) == Keys{"backend.nodes[2].device"});
    CHECK(diff(base, replaced(base, "rate: 1000", "rate: 500")) == Keys{"backend.rate"});
  }
  SECTION("socket, realtime, recording and log_level keys") {
    const std::string next = base +
                             "socket: {path: /tmp/other.sock, max_clients: 4}\n"
                             "realtime: {priority: 50}\n"
                             "recording: {path: /tmp/rec.csv}\n"
                             "log_level: debug\n";
    CHECK(diff(base, next) ==
          Keys{"socket.path", "socket.max_clients", "realtime.priority", "recording.path", "log_level"});
  }
  SECTION("another backend type is that one key") {
    const std::string replay =
        replaced(replaced(base, "type: spi\n  rate: 1000\n  nodes:\n", "type: replay\n  file: x.csv\n"), kNodes, "");
    CHECK(diff(base, replay) == Keys{"backend.type"});
  }
  SECTION("take_reloaded takes the calibration side and keeps the rest as it runs") {
    Config running = parse_config(base, "a.yaml");
    const Config next =
        parse_config(replaced(base, "x: S4,", "x: -S4,") + "filter: {alpha: 0.5}\nlog_level: debug\n", "a.yaml");
    take_reloaded(running, next);
    CHECK(running.filter.alpha == 0.5);
    CHECK(running.log_level == "info");
    CHECK(running.backend.chips[1].axes[0]->sign == 1.0);
    // The next reload of the same file names the same keys again: they are still not applied.
    CHECK(keys_not_applied(running, next) == Keys{"backend.nodes[1].axes.x", "log_level"});
  }
}
