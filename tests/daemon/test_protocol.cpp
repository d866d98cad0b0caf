#include "daemon/client.hpp"
#include "daemon/engine.hpp"
#include "daemon/protocol.hpp"
#include "estimation/estimator.hpp"
#include "io/config.hpp"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <string_view>
#include <vector>

using namespace gfimu::daemon;
using K = Request::Kind;

TEST_CASE("requests are one JSON object per line with a class", "[daemon][protocol]") {
  SECTION("the four requests and VERSION") {
    CHECK(parse_request(R"({"class":"POLL"})").kind == K::kPoll);
    CHECK(parse_request(R"({"class":"STATUS"})").kind == K::kStatus);
    CHECK(parse_request(R"( { "class" : "CONFIG" } )").kind == K::kConfig);
    CHECK(parse_request("{\"class\":\"VERSION\"}\r").kind == K::kVersion);
    CHECK(parse_request(R"({"class":"SHM"})").kind == K::kShm);
  }
  SECTION("WATCH carries enable and rate, defaulting to on at every sample") {
    Request r = parse_request(R"({"class":"WATCH"})");
    CHECK(r.kind == K::kWatch);
    CHECK(r.enable);
    CHECK(r.rate == 0.0);
    r = parse_request(R"({"class":"WATCH","enable":true,"rate":12.5})");
    CHECK(r.kind == K::kWatch);
    CHECK(r.rate == 12.5);
    r = parse_request(R"({"class":"WATCH","enable":false})");
    CHECK(r.kind == K::kWatch);
    CHECK_FALSE(r.enable);
  }
}

TEST_CASE("anything else is an invalid request with a reason", "[daemon][protocol]") {
  const auto bad = [](const char* line, const char* why) {
    const Request r = parse_request(line);
    INFO(line);
    CHECK(r.kind == K::kInvalid);
    CHECK_THAT(r.error, Catch::Contains(why));
  };
  bad("hello", "expected a JSON object");
  bad("", "expected a JSON object");
  bad("{}", "missing \"class\"");
  bad(R"({"class":"FROB"})", "unknown class \"FROB\"");
  bad(R"({"class":5})", "must be a string");
  bad(R"({"class":"POLL","rate":1})", "apply to WATCH only");
  bad(R"({"class":"SHM","enable":true})", "apply to WATCH only");
  bad(R"({"class":"shm"})", "VERSION, SHM)");
  bad(R"({"class":"WATCH","rate":-1})", "0..100000");
  bad(R"({"class":"WATCH","rate":"fast"})", "must be a number");
  bad(R"({"class":"WATCH","enable":1})", "true or false");
  bad(R"({"class":"POLL","x":1})", "unknown member \"x\"");
  bad(R"({"class":"POLL"} junk)", "trailing characters");
  bad(R"({"class":"POLL")", "expected ',' or '}'");
  bad(R"({"class":{"a":1}})", "nested");
  bad(R"({"class":"PO)", "unterminated string");
}

TEST_CASE("formatters write one JSON line and escape strings", "[daemon][protocol]") {
  std::string out;
  SECTION("VERSION names the protocol version") {
    format_version(out, "1.2.3");
    CHECK(out == "{\"class\":\"VERSION\",\"release\":\"1.2.3\",\"proto_major\":1,\"proto_minor\":4}\n");
  }
  SECTION("ERROR escapes quotes, backslashes and control characters") {
    format_error(out, "bad \"x\"\\\n\x01");
    CHECK(out == "{\"class\":\"ERROR\",\"message\":\"bad \\\"x\\\"\\\\\\n\\u0001\"}\n");
  }
  SECTION("SHM describes the ring its fds map") {
    format_shm(out, 1, 2000064, 4096);
    CHECK(out == "{\"class\":\"SHM\",\"layout\":1,\"bytes\":2000064,\"slots\":4096}\n");
  }
  SECTION("the WATCH acknowledgement echoes the request") {
    format_watch_ack(out, true, 10);
    CHECK(out == "{\"class\":\"WATCH\",\"enable\":true,\"rate\":10,\"raw\":false}\n");
    out.clear();
    format_watch_ack(out, true, 0, true);
    CHECK(out == "{\"class\":\"WATCH\",\"enable\":true,\"rate\":0,\"raw\":true}\n");
  }
}

namespace {
// Whether s is valid UTF-8 (RFC 3629), by a decoder of its own, independent of the one
// append_json_string uses.
bool valid_utf8(const std::string& s) {
  for (std::size_t i = 0; i < s.size();) {
    const auto c = static_cast<unsigned char>(s[i]);
    std::size_t n = c < 0x80 ? 1 : (c >> 5) == 6 ? 2 : (c >> 4) == 14 ? 3 : (c >> 3) == 30 ? 4 : 0;
    if (n == 0 || i + n > s.size()) return false;
    std::uint32_t cp = n == 1 ? c : c & (0x7Fu >> n);
    for (std::size_t k = 1; k < n; ++k) {
      const auto d = static_cast<unsigned char>(s[i + k]);
      if ((d & 0xC0) != 0x80) return false;
      cp = (cp << 6) | (d & 0x3Fu);
    }
    static constexpr std::uint32_t kMin[] = {0, 0, 0x80, 0x800, 0x10000};
    if (cp < kMin[n] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return false;
    i += n;
  }
  return true;
}

std::string json_string(std::string_view s, std::size_t max = SIZE_MAX) {
  std::string out;
  append_json_string(out, s, max);
  return out;
}
}  // namespace

TEST_CASE("echoed text is always valid UTF-8 JSON, escaped and bounded", "[daemon][protocol]") {
  SECTION("valid UTF-8 passes unchanged, control characters and DEL are escaped") {
    CHECK(json_string("Beschleunigung \xc3\xa4 \xe2\x82\xac \xf0\x9f\x98\x80") ==
          "\"Beschleunigung \xc3\xa4 \xe2\x82\xac \xf0\x9f\x98\x80\"");
    CHECK(json_string("a\x1b[2Jb\x7f") == "\"a\\u001b[2Jb\\u007f\"");
  }
  SECTION("each byte that is not UTF-8 becomes U+FFFD") {
    CHECK(json_string("x\xff\xfey") == "\"x\\ufffd\\ufffdy\"");
    CHECK(json_string("\xc3") == "\"\\ufffd\"");                                   // a sequence cut short
    CHECK(json_string("\xc0\xaf") == "\"\\ufffd\\ufffd\"");                        // overlong '/'
    CHECK(json_string("\xed\xa0\x80") == "\"\\ufffd\\ufffd\\ufffd\"");             // a UTF-16 surrogate
    CHECK(json_string("\xf4\x90\x80\x80") == "\"\\ufffd\\ufffd\\ufffd\\ufffd\"");  // above U+10FFFF
  }
  SECTION("a long value is cut at a character boundary and ends in an ellipsis") {
    CHECK(json_string("abcdef", 6) == "\"abcdef\"");
    CHECK(json_string("abcdefg", 6) == "\"abcdef\\u2026\"");
    CHECK(json_string("abcde\xc3\xa4", 6) == "\"abcde\\u2026\"");  // never half of the a-umlaut
    const std::string big(300000, 'x');
    CHECK(json_string(big, kMaxEchoBytes).size() == kMaxEchoBytes + 2 + 6);
  }
  SECTION("random bytes: valid UTF-8, within 6 bytes per input byte, and nothing raw below 0x20") {
    std::uint32_t r = 12345;
    for (int k = 0; k < 2000; ++k) {
      std::string in(static_cast<std::size_t>(k % 97), '\0');
      for (auto& c : in) {
        r = r * 1664525u + 1013904223u;
        c = static_cast<char>(r >> 24);
      }
      const std::string out = json_string(in, 64);
      INFO(k);
      REQUIRE(valid_utf8(out));
      REQUIRE(out.size() <= 6 * 64 + 8);
      REQUIRE(std::none_of(out.begin(), out.end(), [](char c) { return static_cast<unsigned char>(c) < 0x20; }));
    }
  }
}

TEST_CASE("a STATE line carries seq, t, a, w, dw, their stds and named flags", "[daemon][protocol]") {
  PublishedState s;
  s.seq = 42;
  s.t = 0.1;
  for (std::size_t i = 0; i < 9; ++i) {
    s.x[i] = static_cast<double>(i) + 0.5;
    s.sd[i] = 0.01 * static_cast<double>(i + 1);
  }
  s.flags = gfimu::kFlagInitialising | kFlagDegraded;
  s.nis = 3.25;
  std::string out;
  format_state(out, s);
  CHECK(out.back() == '\n');
  CHECK(out.find('\n') == out.size() - 1);
  CHECK_THAT(out, Catch::StartsWith("{\"class\":\"STATE\",\"seq\":42,\"t\":0.1,\"a\":[0.5,1.5,2.5],\"w\":[3.5,4.5,5.5],"
                                    "\"dw\":[6.5,7.5,8.5],\"a_std\":[0.01,0.02,0.03]"));
  CHECK_THAT(out, Catch::Contains("\"flags\":[\"initialising\",\"degraded\"],\"flag_bits\":257,\"nis\":3.25"));

  SECTION("the CSV row of gfimuctl --csv copies the numbers unchanged, in the header's order") {
    s.sign_conf = {0.75, 0.5, 1.0};
    s.q = {0.5, 0.5, 0.5, 0.5};  // 120 deg about (1,1,1): R = [0 0 1; 1 0 0; 0 1 0], exactly

    s.yaw_std = 0.04;
    out.clear();
    format_state(out, s);
    std::string row;
    REQUIRE(state_csv_row(out, row));
    CHECK(row ==
          "0.1,42,0.5,1.5,2.5,3.5,4.5,5.5,6.5,7.5,8.5,0.01,0.02,0.03,0.04,0.05,0.06,0.07,0.08,0.09,257,"
          "0.75,0.5,1,0.5,0.5,0.5,0.5,1.5707963267948966,-0,1.5707963267948966,0.04,3.25\n");  // pitch asin(-0)
    const std::string header = state_csv_header(false);
    CHECK(header ==
          "t,seq,ax,ay,az,wx,wy,wz,dwx,dwy,dwz,sd_ax,sd_ay,sd_az,sd_wx,sd_wy,sd_wz,sd_dwx,sd_dwy,sd_dwz,flags,"
          "p_sign_wx,p_sign_wy,p_sign_wz,qw,qx,qy,qz,roll,pitch,yaw,yaw_std,nis\n");
    CHECK(std::count(row.begin(), row.end(), ',') == std::count(header.begin(), header.end(), ','));
    CHECK_FALSE(state_has_smoothed(out));
    CHECK(message_class(out) == "STATE");
    CHECK_FALSE(state_csv_row("{\"class\":\"STATE\",\"seq\":1}", row));  // members missing
  }
  SECTION("\"smoothed\" only with smoothing: null until a state exists, then an object at the end") {
    CHECK(out.find("smoothed") == std::string::npos);
    s.smoothing = true;
    std::string none;
    format_state(none, s);
    CHECK_THAT(none, Catch::EndsWith(",\"smoothed\":null}\n"));
    s.smoothed.valid = true;
    s.smoothed.seq = 37;
    s.smoothed.t = 0.08;
    s.smoothed.x[3] = 2.0;
    s.smoothed.sd[8] = 0.25;
    std::string with;
    format_state(with, s);
    CHECK_THAT(with, Catch::EndsWith(",\"smoothed\":{\"seq\":37,\"t\":0.08,\"a\":[0,0,0],\"w\":[2,0,0],\"dw\":[0,0,0],"
                                     "\"a_std\":[0,0,0],\"w_std\":[0,0,0],\"dw_std\":[0,0,0.25]}}\n"));
    std::string row;
    REQUIRE(state_csv_row(with, row));
    CHECK_THAT(row, Catch::StartsWith("0.1,42,0.5,1.5,2.5,"));               // the zero-lag state, not the smoothed one
    CHECK_THAT(row, Catch::EndsWith(",257,0,0,0,1,0,0,0,0,-0,0,0,3.25\n"));  // no smoothed columns unasked
    CHECK(state_has_smoothed(with));
    CHECK(state_has_smoothed(none));
    const std::string header = state_csv_header(true);
    const auto commas = std::count(header.begin(), header.end(), ',');
    CHECK_THAT(header, Catch::EndsWith(",nis,s_seq,s_t,s_ax,s_ay,s_az,s_wx,s_wy,s_wz,s_dwx,s_dwy,s_dwz,s_sd_ax,s_sd_ay,"
                                       "s_sd_az,s_sd_wx,s_sd_wy,s_sd_wz,s_sd_dwx,s_sd_dwy,s_sd_dwz\n"));
    row.clear();
    REQUIRE(state_csv_row(with, row, true));
    CHECK_THAT(row, Catch::EndsWith(",3.25,37,0.08,0,0,0,2,0,0,0,0,0,0,0,0,0,0,0,0,0,0.25\n"));
    CHECK(std::count(row.begin(), row.end(), ',') == commas);
    row.clear();
    REQUIRE(state_csv_row(none, row, true));  // null: empty smoothed fields
    CHECK_THAT(row, Catch::EndsWith(",3.25,,,,,,,,,,,,,,,,,,,,\n"));
    CHECK(std::count(row.begin(), row.end(), ',') == commas);
  }
}

TEST_CASE("no formatter ever prints NaN or Inf", "[daemon][protocol]") {
  PublishedState s;
  s.t = 1.0;
  CHECK(state_is_finite(s));
  s.x[4] = std::numeric_limits<double>::quiet_NaN();
  CHECK_FALSE(state_is_finite(s));
  s.sd[0] = std::numeric_limits<double>::infinity();
  std::string out;
  format_state(out, s);
  CHECK(out.find("nan") == std::string::npos);
  CHECK(out.find("inf") == std::string::npos);
  CHECK_THAT(out, Catch::Contains("\"w\":[0,null,0]"));
  std::string n;
  append_json_number(n, -std::numeric_limits<double>::infinity());
  CHECK(n == "null");
}

TEST_CASE("watch decimation follows the samples' own clock", "[daemon][protocol]") {
  // 250 Hz samples watched at 10 Hz: one state per 0.1 s bucket, including t = k/10
  // values that are not exactly representable.
  WatchDecimator d(10.0);
  std::vector<double> passed;
  for (int k = 0; k < 250; ++k) {
    const double t = k * 0.004;
    if (d.pass(t)) passed.push_back(t);
  }
  REQUIRE(passed.size() == 10);
  for (size_t i = 0; i < passed.size(); ++i) CHECK(passed[i] == Approx(0.1 * static_cast<double>(i)).margin(1e-12));
  CHECK(watch_bucket(0.3, 10.0) == 3);  // 0.3 * 10 = 2.9999999999999996
  CHECK(watch_bucket(0.299, 10.0) == 2);
  // Rate 0 passes every state, repeats included; a fresh decimator passes the first state.
  WatchDecimator all;
  CHECK((all.pass(1.0) && all.pass(1.0) && all.pass(0.5)));
  WatchDecimator slow(1.0);
  CHECK(slow.pass(7.9));
  CHECK_FALSE(slow.pass(7.95));
  CHECK(slow.pass(8.0));
}

TEST_CASE("STATUS is formatted from a plain report, shortened when its echoes are huge", "[daemon][protocol]") {
  StatusReport r;
  r.release = "1.2.3";
  r.ready = true;
  r.health.filter.samples = 7;
  r.health.filter.faulty_mask = 0b101;
  r.backend = "replay";
  r.backend_state = "stalled";
  r.backend_down = true;
  r.backend_counters = {{"skipped_gaps", 2}};
  r.sensors = {"S1", "S2", "S3"};
  r.events = {{1.5, "backend stalled"}};
  r.events_total = 1;
  r.not_applied = {"socket.path"};
  std::string out;
  format_status(out, r);
  CHECK_THAT(out, Catch::StartsWith("{\"class\":\"STATUS\",\"release\":\"1.2.3\",\"uptime\":0,\"samples\":7,"));
  CHECK_THAT(out,
             Catch::Contains("\"health\":\"degraded\",\"health_reason\":\"backend stalled; faulty sensors S1,S3\""));
  CHECK_THAT(out, Catch::Contains("\"backend_counters\":{\"skipped_gaps\":2}"));
  CHECK_THAT(out, Catch::Contains("\"faulty_sensors\":[\"S1\",\"S3\"],\"excluded_sensors\":[]}"));
  CHECK_THAT(out, Catch::Contains("\"still_samples\":0,\"last_still\":null,\"offset_change\":[0,0,0]"));
  r.health.filter.still_samples = 40;
  r.health.filter.has_still = true;
  r.health.filter.last_still = 12.5;
  r.health.filter.offset_change[1] = 0.25f;
  r.health.filter.offset_fault_mask = 0b010;
  out.clear();
  format_status(out, r);
  CHECK_THAT(out, Catch::Contains("\"still_samples\":40,\"last_still\":12.5,\"offset_change\":[0,0.25,0],"
                                  "\"offset_faulty_sensors\":[\"S2\"]"));
  CHECK_THAT(out, Catch::Contains("\"events\":[{\"uptime\":1.5,\"event\":\"backend stalled\"}]"));
  CHECK_THAT(out, Catch::Contains("\"not_applied\":[\"socket.path\"]}"));
  CHECK_THAT(out, Catch::EndsWith("\"recording\":{\"state\":\"off\"},\"ready\":true}\n"));
  CHECK(out.find('\n') == out.size() - 1);

  // Texts too long even when cut to kMaxEchoBytes each: the counters alone.
  r.not_applied.assign(kMaxNotApplied, std::string(kMaxEchoBytes, 'k'));
  r.events.assign(32, StatusEvent{0.0, std::string(kMaxEchoBytes, 'e')});
  r.backend_counters.assign(2000, {std::string(40, 'c'), 1});
  out.clear();
  format_status(out, r);
  CHECK(out ==
        "{\"class\":\"STATUS\",\"release\":\"1.2.3\",\"samples\":7,\"dropped\":0,\"backend_state\":\"stalled\","
        "\"shortened\":true,\"ready\":true}\n");
}

TEST_CASE("STATUS timing: per node, when its readings were taken, read back and tabled for gfimuctl",
          "[daemon][protocol][timing]") {
  StatusReport r;
  r.sensors = {"S1", "S2", "S3", "S4", "S\"5", "S6"};
  r.nodes = {{"/dev/spidev0.0", {0, 1, 2}}, {"/dev/spidev0.1", {3, 4, 5}}, {"/dev/spidev0.2", {}}};
  r.timing.window = 1.0;
  r.timing.nodes = 3;
  r.timing.node[0] = {1000, 12.5e-6, 0.25e-6, 1e-6};
  r.timing.node[1] = {1000, 262.5e-6, 80e-6, 300e-6};
  std::string out;
  format_status(out, r);
  CHECK_THAT(out, Catch::Contains("\"timing_window\":1,\"timing\":[{\"node\":\"/dev/spidev0.0\",\"channels\":[\"S1\","
                                  "\"S2\",\"S3\"],\"samples\":1000,\"offset_mean\":1.25e-05,\"offset_std\":2.5e-07,"
                                  "\"offset_spread\":1e-06},"));
  // A node without samples in the window has no figures (null), never a made-up 0.
  CHECK_THAT(out, Catch::Contains("{\"node\":\"/dev/spidev0.2\",\"channels\":[],\"samples\":0,\"offset_mean\":null,"
                                  "\"offset_std\":null,\"offset_spread\":null}]"));
  double window = 0;
  const auto rows = parse_status_timing(out, &window);
  REQUIRE(rows);
  CHECK(window == 1.0);
  REQUIRE(rows->size() == 3);
  CHECK((*rows)[1].node == "/dev/spidev0.1");
  CHECK((*rows)[1].channels == std::vector<std::string>{"S4", "S\"5", "S6"});
  CHECK((*rows)[1].samples == 1000);
  CHECK(*(*rows)[1].mean == Approx(262.5e-6));
  CHECK(*(*rows)[1].spread == Approx(300e-6));
  CHECK_FALSE((*rows)[2].mean);
  const std::string table = format_timing_table(*rows, window);
  CHECK_THAT(table, Catch::StartsWith("node            channels   samples  mean [us]  std [us]  spread [us]\n"));
  CHECK_THAT(table, Catch::Contains("/dev/spidev0.1  S4,S\"5,S6     1000      262.5      80.0        300.0\n"));
  CHECK_THAT(table, Catch::Contains("/dev/spidev0.2                   0          -         -            -\n"));
  CHECK_THAT(table, Catch::EndsWith("over the last 1.0 s)\n"));
  // A backend without nodes (a log replay): an empty list. Not a STATUS: nothing.
  out.clear();
  format_status(out, StatusReport{});
  REQUIRE(parse_status_timing(out));
  CHECK(parse_status_timing(out)->empty());
  CHECK_FALSE(parse_status_timing("{\"class\":\"STATUS\"}"));
  CHECK_FALSE(parse_status_timing("{\"timing\":[{\"node\":3}]}"));
}

namespace {
// The sensors: section of a 12-sensor unit (four triads), S4 with `extra` (e.g. a delay).
std::string unit_sensors_yaml(const std::string& s4_extra = "") {
  std::string yaml = "sensors:\n";
  const char* pos[4] = {"[0.05, 0, 0]", "[-0.025, 0.0433, 0]", "[-0.025, -0.0433, 0]", "[0, 0, 0.05]"};
  const char* axis[3] = {"[1, 0, 0]", "[0, 1, 0]", "[0, 0, 1]"};
  for (int i = 0; i < 12; ++i) {
    yaml += "  - {name: S" + std::to_string(i + 1) + ", position: " + pos[i / 3] + ", axis: " + axis[i % 3] +
            ", noise_std: 0.05" + (i == 3 ? s4_extra : "") + "}\n";
  }
  return yaml;
}
}  // namespace

TEST_CASE("CONFIG lists the active engine's sensors, calibration, filter and backend", "[daemon][protocol]") {
  std::string yaml = unit_sensors_yaml(", delay: 0.00025");
  yaml += "backend: {type: replay, file: run.csv, speed: 2}\n";
  const gfimu::Config cfg = gfimu::parse_config(yaml, "unit.yaml");
  const auto engine = make_engine(cfg, 3);
  std::string out;
  format_config(out, *engine, cfg.backend);
  CHECK_THAT(out,
             Catch::StartsWith("{\"class\":\"CONFIG\",\"file\":\"unit.yaml\",\"n\":12,\"sensors\":[{\"name\":\"S1\","
                               "\"position\":[0.05,0,0],\"axis\":[1,0,0],\"noise_std\":0.05,\"offset\":0,"
                               "\"delay\":0},"));
  CHECK_THAT(out, Catch::Contains("{\"name\":\"S4\",\"position\":[-0.025,0.0433,0],\"axis\":[1,0,0],"
                                  "\"noise_std\":0.05,\"offset\":0,\"delay\":0.00025}"));
  CHECK_THAT(out, Catch::Contains(",\"settle_time\":0.2,\"align\":true}"));
  CHECK_THAT(out, Catch::Contains("],\"calibration\":{\"source\":\"geometry\",\"hash\":\"" + engine->hash + "\""));
  CHECK_THAT(out, Catch::Contains("\"generation\":3,\"A\":[["));
  CHECK_THAT(out, Catch::Contains("\"smoothing\":{\"lag\":0}"));
  CHECK_THAT(out,
             Catch::EndsWith(",\"backend\":{\"type\":\"replay\",\"file\":\"run.csv\",\"speed\":2,\"loop\":false}}\n"));
  CHECK(out.find('\n') == out.size() - 1);
}

TEST_CASE("CONFIG names the ADXL355 synchronisation of a chip backend", "[daemon][protocol]") {
  std::string yaml = unit_sensors_yaml();
  yaml += "backend:\n  type: spi\n  rate: 1000\n  sync: external_interpolated\n  nodes:\n";
  for (int k = 0; k < 4; ++k) {
    yaml += "    - {device: /dev/spidev0." + std::to_string(k) + ", axes: {x: S" + std::to_string(3 * k + 1) +
            ", y: S" + std::to_string(3 * k + 2) + ", z: S" + std::to_string(3 * k + 3) + "}}\n";
  }
  const gfimu::Config cfg = gfimu::parse_config(yaml, "spi.yaml");
  const auto engine = make_engine(cfg, 1);
  std::string out;
  format_config(out, *engine, cfg.backend);
  CHECK_THAT(out, Catch::Contains("\"backend\":{\"type\":\"spi\","));
  CHECK_THAT(out, Catch::EndsWith(",\"sync\":\"external_interpolated\",\"ext_clk\":false}}\n"));
}
