// The hardware backend sections of the config: the shipped examples load, and mistakes
// are refused naming the key.
#include "io/config.hpp"

#include <catch2/catch.hpp>

#include <fstream>
#include <sstream>

using namespace gfimu;

namespace {
std::string read(const std::string& rel) {
  std::ifstream in(std::string(GFIMU_SOURCE_DIR) + "/" + rel);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}
std::string error_of(const std::string& text) {
  try {
    parse_config(text, "hw.yaml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}
std::string replace(std::string s, const std::string& a, const std::string& b) {
  const auto p = s.find(a);
  REQUIRE(p != std::string::npos);
  return s.replace(p, a.size(), b);
}
}  // namespace

TEST_CASE("config/gfimu.yaml, the annotated example, loads and states the built-in defaults", "[hal][config]") {
  // Every value the example writes out is the default it documents: a change of a default
  // in the code that the example does not follow fails here.
  const Config c = parse_config(read("config/gfimu.yaml"), "gfimu.yaml");
  const FilterConfig f, &g = c.filter;
  REQUIRE((g.integration == f.integration && g.rotating_a == f.rotating_a && g.adaptive == f.adaptive &&
           g.keep_sign == f.keep_sign && g.sign_margin == f.sign_margin));
  REQUIRE((g.linear_accel == f.linear_accel && g.lin_tau == f.lin_tau && g.lin_std == f.lin_std &&
           g.lin_burst == f.lin_burst && g.sign_std_scale == f.sign_std_scale &&
           g.observability_rate == f.observability_rate));
  REQUIRE((g.alpha == f.alpha && g.beta == f.beta && g.kappa == f.kappa));
  REQUIRE((g.q_a == f.q_a && g.q_w == f.q_w && g.q_dw == f.q_dw));
  REQUIRE((g.init_std_a == f.init_std_a && g.init_std_w == f.init_std_w && g.init_std_dw == f.init_std_dw));
  REQUIRE((g.max_gap == f.max_gap && g.settle_time == f.settle_time));
  const HealthConfig h, &k = c.health;
  REQUIRE((k.max_abs == h.max_abs && k.full_scale == h.full_scale && k.clip_samples == h.clip_samples &&
           k.stuck_samples == h.stuck_samples && k.recover_samples == h.recover_samples &&
           k.nis_window == h.nis_window && k.nis_limit == h.nis_limit));
  const RealtimeConfig r;
  REQUIRE((c.realtime.priority == r.priority && c.realtime.cpu == r.cpu && c.realtime.mlockall == r.mlockall));
  REQUIRE(c.smoothing.lag == SmoothingConfig{}.lag);
  REQUIRE(c.sensors.size() >= 12);
}

TEST_CASE("the example hardware configs load", "[hal][config]") {
  const Config spi = parse_config(read("config/spi-4x-adxl355.yaml"), "spi.yaml");
  REQUIRE(spi.backend.type == "spi");
  REQUIRE(spi.backend.chips.size() == 4);
  REQUIRE(spi.backend.chips[3].device == "/dev/spidev0.3");
  REQUIRE(spi.backend.chips[3].axes[2]->index == 11);
  REQUIRE(spi.backend.drdy_chip == "/dev/gpiochip0");
  REQUIRE(spi.backend.drdy_line == 17);
  REQUIRE(spi.backend.spi_speed_hz == 5000000);

  const Config i2c = parse_config(read("config/i2c-4x-adxl355.yaml"), "i2c.yaml");
  REQUIRE(i2c.backend.chips[1].address == 0x53);
  REQUIRE(i2c.backend.chips[3].axes[0]->sign == -1.0);
  REQUIRE(i2c.backend.chips[3].axes[0]->sensor == "S10");
  REQUIRE(i2c.backend.range_g == 4);

  const Config can = parse_config(read("config/can-4-nodes.yaml"), "can.yaml");
  REQUIRE(can.backend.can_nodes.size() == 4);
  REQUIRE(can.backend.sync);
  REQUIRE(can.backend.sync_id == 0x80);
  REQUIRE(can.backend.can_nodes[2].id == 0x183);
  REQUIRE(can.backend.can_nodes[2].counter->signal.start == 48);
  REQUIRE(can.backend.can_nodes[2].signals[1].signal.scale == 0.00980665);
  REQUIRE(can.backend.can_nodes[2].signals[1].target->index == 7);
}

TEST_CASE("hardware config mistakes are refused with the key", "[hal][config]") {
  const std::string spi = read("config/spi-4x-adxl355.yaml");
  const std::string can = read("config/can-4-nodes.yaml");
  REQUIRE_THAT(error_of(replace(spi, "z: S12", "z: S99")),
               Catch::Contains("backend.nodes[3].axes.z") && Catch::Contains("'S99' is not a sensor"));
  REQUIRE_THAT(error_of(replace(spi, "z: S12", "z: S11")), Catch::Contains("'S11' is mapped twice"));
  REQUIRE_THAT(error_of(replace(spi, ", z: S12}", "}")), Catch::Contains("'S12' is not mapped"));
  REQUIRE_THAT(error_of(replace(spi, "range_g: 2 ", "range_g: 3 ")), Catch::Contains("backend.range_g"));
  REQUIRE_THAT(error_of(replace(spi, "type: spi", "type: usb")), Catch::Contains("'usb' is not a backend"));
  REQUIRE_THAT(error_of(replace(spi, "fifo: false", "fifo: false\n  speed: 2")),
               Catch::Contains("key 'backend.speed'") && Catch::Contains("unknown key"));
  REQUIRE_THAT(error_of(replace(can, "    - id: 0x182\n      counter: {start: 48, length: 8}\n", "    - id: 0x182\n")),
               Catch::Contains("every node has a counter"));
  REQUIRE_THAT(error_of(replace(can, "id: 0x182", "id: 0x181")), Catch::Contains("duplicate CAN id"));
  REQUIRE_THAT(error_of(replace(can, "id: 0x182", "id: 0x982")), Catch::Contains("backend.nodes[1].id"));
  REQUIRE_THAT(error_of(replace(can, "byte_order: little_endian, signed: true, scale: 0.00980665}\n    - id: 0x182",
                                "byte_order: middle, signed: true, scale: 0.00980665}\n    - id: 0x182")),
               Catch::Contains("little_endian or big_endian"));
}

TEST_CASE("ADXL355 synchronisation and per-chip data-ready lines: parsed, and what the datasheet rules out refused",
          "[hal][config][sync]") {
  const std::string spi = read("config/spi-4x-adxl355.yaml");
  const Config def = parse_config(spi, "spi.yaml");
  CHECK(def.backend.chip_sync == hal::ChipSync::kInternal);
  CHECK_FALSE(def.backend.ext_clk);
  CHECK(def.backend.chips[1].drdy_chip.empty());

  const auto with = [&](const std::string& sync, const std::string& ext_clk) {
    return replace(replace(spi, "sync: internal ", "sync: " + sync + " "), "ext_clk: false ",
                   "ext_clk: " + ext_clk + " ");
  };
  const Config ext = parse_config(with("external", "true"), "spi.yaml");
  CHECK(ext.backend.chip_sync == hal::ChipSync::kExternal);
  CHECK(ext.backend.ext_clk);
  CHECK(parse_config(with("external_interpolated", "false"), "spi.yaml").backend.chip_sync ==
        hal::ChipSync::kExternalInterpolated);
  CHECK(parse_config(with("external_interpolated", "true"), "spi.yaml").backend.ext_clk);
  CHECK(parse_config(with("internal", "true"), "spi.yaml").backend.ext_clk);

  // EXT_SYNC = 01 without EXT_CLK resets the filters on every pulse (Table 12).
  CHECK_THAT(error_of(with("external", "false")),
             Catch::Contains("backend.sync") && Catch::Contains("ext_clk: true") && Catch::Contains("Table 12"));
  CHECK_THAT(error_of(with("sometimes", "false")),
             Catch::Contains("backend.sync") && Catch::Contains("'sometimes' is not a mode"));
  CHECK_THAT(error_of(with("internal", "maybe")), Catch::Contains("backend.ext_clk"));
  // The external clock is 256 x the ODR: the rate must be one.
  CHECK_THAT(error_of(replace(with("external", "true"), "rate: 1000 ", "rate: 900 ")),
             Catch::Contains("backend.rate") && Catch::Contains("4000 / 2^k"));
  CHECK(parse_config(replace(with("external_interpolated", "false"), "rate: 1000 ", "rate: 900 "), "spi.yaml")
            .backend.rate == 900);

  // A chip's own line; the common line named again: that chip drives it.
  const std::string own = replace(replace(spi, "{device: /dev/spidev0.1, axes:",
                                          "{device: /dev/spidev0.1, drdy: {chip: /dev/gpiochip0, line: 27}, axes:"),
                                  "{device: /dev/spidev0.0, axes:",
                                  "{device: /dev/spidev0.0, drdy: {chip: /dev/gpiochip0, line: 17}, axes:");
  const Config o = parse_config(own, "spi.yaml");
  CHECK(o.backend.chips[1].drdy_chip == "/dev/gpiochip0");
  CHECK(o.backend.chips[1].drdy_line == 27);
  CHECK(o.backend.chips[0].drdy_line == 17);
  CHECK(o.backend.chips[2].drdy_chip.empty());
  CHECK_THAT(error_of(replace(own, "line: 27}, axes:", "line: 17}, axes:")),
             Catch::Contains("backend.nodes[1].drdy") && Catch::Contains("same line"));
  CHECK_THAT(error_of(replace(own, "line: 27}, axes:", "pin: 27}, axes:")), Catch::Contains("backend.nodes[1].drdy"));
  // With EXT_CLK and external synchronisation the chip has no data-ready output.
  CHECK_THAT(error_of(replace(replace(own, "sync: internal ", "sync: external "), "ext_clk: false ", "ext_clk: true ")),
             Catch::Contains("backend.nodes[0].drdy") && Catch::Contains("no data-ready output"));
  CHECK(
      parse_config(replace(own, "sync: internal ", "sync: external_interpolated "), "spi.yaml").backend.chips.size() ==
      4);
  // CAN keeps its own sync: {id}.
  CHECK(parse_config(read("config/can-4-nodes.yaml"), "can.yaml").backend.sync);
  CHECK_THAT(error_of(replace(read("config/can-4-nodes.yaml"), "rate: 250\n", "rate: 250\n  ext_clk: true\n")),
             Catch::Contains("backend.ext_clk") && Catch::Contains("unknown key"));
}
