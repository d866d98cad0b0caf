// The bridge's pure parts: topics, the imu payload (sensor_msgs/Imu conventions), the
// WATCH request that decimates, the back-off, the password file and the mqtt: section.
#include "bridge/format.hpp"
#include "io/config.hpp"
#include "io/config_writer.hpp"

#include <sys/stat.h>
#include <unistd.h>
#include <catch2/catch.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <regex>
#include <string>
#include <vector>

using namespace gfimu;
using namespace gfimu::bridge;
namespace fs = std::filesystem;

namespace {
// A STATE line as gfimud formats it (docs/protocol.md), with a smoothed member whose
// numbers differ, so that a parser reading the nested object would be caught.
std::string state_line(const std::string& q = "[0.9,0.1,0.2,0.3]", int flag_bits = 0,
                       const std::string& w_std = "[0.01,0.02,0.03]") {
  return R"({"class":"STATE","seq":7,"t":12.25,"a":[0.5,-0.25,9.75],"w":[1.5,-2,3.25],"dw":[0.1,0.2,0.3],)"
         R"("a_std":[0.1,0.2,0.3],"w_std":)" +
         w_std + R"(,"dw_std":[1,1,1],"flags":[],"flag_bits":)" + std::to_string(flag_bits) +
         R"(,"nis":3,"sign_conf":[1,1,1],"q":)" + q +
         R"(,"rpy":[0,0,0],"yaw_std":0.5,"rx_mono":1,"pub_mono":1,)"
         R"("smoothed":{"seq":1,"t":11,"a":[7,7,7],"w":[8,8,8],"dw":[9,9,9],"a_std":[1,1,1],"w_std":[1,1,1],"dw_std":[1,1,1]}})";
}

// The numbers of a JSON array member "key":[...] of a flat text.
std::vector<double> numbers_of(const std::string& json, const std::string& key) {
  const std::regex re("\"" + key + "\":\\[([^\\]]*)\\]");
  std::smatch m;
  REQUIRE(std::regex_search(json, m, re));
  std::vector<double> out;
  std::string s = m[1].str();
  for (std::size_t b = 0; b <= s.size();) {
    const std::size_t e = std::min(s.find(',', b), s.size());
    out.push_back(std::stod(s.substr(b, e - b)));
    b = e + 1;
  }
  return out;
}

double number_after(const std::string& json, const std::string& path) {
  const auto p = json.find(path);
  REQUIRE(p != std::string::npos);
  return std::stod(json.substr(p + path.size()));
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

struct TempDir {
  fs::path dir;
  TempDir() {
    char tmpl[] = "/tmp/gfimu-bridge-test-XXXXXX";
    dir = ::mkdtemp(tmpl);
  }
  ~TempDir() { fs::remove_all(dir); }
  std::string write(const std::string& name, const std::string& text, mode_t mode) const {
    const auto p = dir / name;
    std::ofstream(p) << text;
    ::chmod(p.c_str(), mode);
    return p.string();
  }
};

std::string twelve_sensors() {
  std::vector<Sensor> s;
  const double L = 0.05;
  const Vec3 nodes[4] = {{L, 0, 0}, {-L / 2, L * 0.866, 0}, {-L / 2, -L * 0.866, 0}, {0, 0, L}};
  for (int i = 0; i < 12; ++i) s.push_back({"S" + std::to_string(i + 1), nodes[i / 3], Vec3::Unit(i % 3), 0.05});
  return sensors_yaml(s);
}
}  // namespace

TEST_CASE("topics are PREFIX/UNIT/state, imu and status", "[bridge]") {
  const Topics t = make_topics("site1/gfimu", "rig-7");
  CHECK(t.state == "site1/gfimu/rig-7/state");
  CHECK(t.imu == "site1/gfimu/rig-7/imu");
  CHECK(t.status == "site1/gfimu/rig-7/status");
}

TEST_CASE("a STATE line is read at the top level, not from its smoothed member", "[bridge]") {
  StateFields f;
  REQUIRE(parse_state(state_line(), f));
  CHECK(f.t == 12.25);
  CHECK(f.w == std::array<double, 3>{1.5, -2, 3.25});
  CHECK(f.a == std::array<double, 3>{0.5, -0.25, 9.75});
  CHECK(f.w_std == std::array<double, 3>{0.01, 0.02, 0.03});
  CHECK(f.q == std::array<double, 4>{0.9, 0.1, 0.2, 0.3});
  CHECK(f.yaw_std == 0.5);
  SECTION("other classes and truncated lines are refused") {
    CHECK_FALSE(parse_state(R"({"class":"STATUS","t":1})", f));
    CHECK_FALSE(parse_state(state_line().substr(0, 60), f));
    CHECK_FALSE(parse_state("", f));
  }
}

TEST_CASE("imu payload follows sensor_msgs/Imu: xyzw order, diagonal covariances from the stds", "[bridge]") {
  StateFields f;
  REQUIRE(parse_state(state_line(), f));
  std::string out;
  REQUIRE(imu_json(f, "rig-7", out));
  SECTION("header stamp from the sample's t, split into sec and nanosec") {
    CHECK(number_after(out, "\"sec\":") == 12);
    CHECK(number_after(out, "\"nanosec\":") == 250000000);
    CHECK(out.find(R"("frame_id":"rig-7")") != std::string::npos);
  }
  SECTION("STATE's q [w x y z] becomes orientation {x y z w}") {
    CHECK(out.find(R"("orientation":{"x":0.1,"y":0.2,"z":0.3,"w":0.9})") != std::string::npos);
  }
  SECTION("the vectors are w and a in the body frame") {
    CHECK(out.find(R"("angular_velocity":{"x":1.5,"y":-2,"z":3.25})") != std::string::npos);
    CHECK(out.find(R"("linear_acceleration":{"x":0.5,"y":-0.25,"z":9.75})") != std::string::npos);
  }
  SECTION("covariances: row-major 3x3, variances on the diagonal") {
    const auto cw = numbers_of(out, "angular_velocity_covariance");
    REQUIRE(cw.size() == 9);
    CHECK(cw[0] == Approx(1e-4).epsilon(1e-12));
    CHECK(cw[4] == Approx(4e-4).epsilon(1e-12));
    CHECK(cw[8] == Approx(9e-4).epsilon(1e-12));
    for (int i : {1, 2, 3, 5, 6, 7}) CHECK(cw[static_cast<std::size_t>(i)] == 0);
    const auto ca = numbers_of(out, "linear_acceleration_covariance");
    CHECK(ca[0] == Approx(0.01).epsilon(1e-12));
    CHECK(ca[8] == Approx(0.09).epsilon(1e-12));
    const auto co = numbers_of(out, "orientation_covariance");
    CHECK(co[0] == 0);  // roll, pitch: no variance known
    CHECK(co[4] == 0);
    CHECK(co[8] == Approx(0.25).epsilon(1e-12));  // yaw_std^2
  }
  SECTION("the payload has no NaN, Infinity or stray text") {
    for (const char* bad : {":nan", ":-nan", "NaN", "inf", "Infinity", "null"})
      CHECK(out.find(bad) == std::string::npos);
    CHECK(out.front() == '{');
    CHECK(out.back() == '}');
  }
}

TEST_CASE("imu marks what has no estimate with -1 in element 0, as ROS defines", "[bridge]") {
  std::string out;
  StateFields f;
  SECTION("no orientation (q null)") {
    REQUIRE(parse_state(state_line("[null,null,null,null]"), f));
    REQUIRE(imu_json(f, "u", out));
    const auto co = numbers_of(out, "orientation_covariance");
    CHECK(co[0] == -1);
    CHECK(co[8] == 0);
    CHECK(numbers_of(out, "angular_velocity_covariance")[0] > 0);
  }
  SECTION("no rate std (null)") {
    REQUIRE(parse_state(state_line("[1,0,0,0]", 0, "[null,0.1,0.1]"), f));
    REQUIRE(imu_json(f, "u", out));
    CHECK(numbers_of(out, "angular_velocity_covariance")[0] == -1);
    CHECK(numbers_of(out, "orientation_covariance")[0] == 0);
  }
}

TEST_CASE("imu is not published for invalid or stale states", "[bridge]") {
  StateFields f;
  std::string out = "kept";
  REQUIRE(parse_state(state_line("[1,0,0,0]", 16), f));
  CHECK_FALSE(imu_json(f, "u", out));
  REQUIRE(parse_state(state_line("[1,0,0,0]", 512 | 16), f));
  CHECK_FALSE(imu_json(f, "u", out));
  CHECK(out == "kept");
  REQUIRE(parse_state(state_line("[1,0,0,0]", 1 | 256), f));  // initialising, degraded: published
  CHECK(imu_json(f, "u", out));
}

TEST_CASE("imu stamp of a negative or rounding-up t stays in 0..999999999 ns", "[bridge]") {
  StateFields f;
  REQUIRE(parse_state(state_line(), f));
  std::string out;
  f.t = -1.25;
  REQUIRE(imu_json(f, "u", out));
  CHECK(number_after(out, "\"sec\":") == -2);
  CHECK(number_after(out, "\"nanosec\":") == 750000000);
  out.clear();
  f.t = 2.9999999999;
  REQUIRE(imu_json(f, "u", out));
  CHECK(number_after(out, "\"sec\":") == 3);
  CHECK(number_after(out, "\"nanosec\":") == 0);
}

TEST_CASE("decimation is the daemon's: the WATCH request carries mqtt.rate", "[bridge]") {
  CHECK(watch_request(25) == R"({"class":"WATCH","enable":true,"rate":25})");
  CHECK(watch_request(0) == R"({"class":"WATCH","enable":true,"rate":0})");
  CHECK(watch_request(-3) == R"({"class":"WATCH","enable":true,"rate":0})");
}

TEST_CASE("back-off doubles from base to the cap, jitter only shortens, reset starts over", "[bridge]") {
  Backoff b(0.5, 30.0, 0.25);
  const double seq[] = {0.5, 1, 2, 4, 8, 16, 30, 30, 30};
  for (const double want : seq) CHECK(b.next(0.0) == Approx(want));
  for (int i = 0; i < 2000; ++i) {
    const double d = b.next(0.999);
    CHECK(d <= 30.0);
    CHECK(d >= 30.0 * 0.75);
  }
  b.reset();
  CHECK(b.next(1.0) == Approx(0.5 * 0.75));
  CHECK(b.next(0.5) == Approx(1.0 * (1 - 0.125)));
}

TEST_CASE("password file: first line without its newline; others' access refused naming the file", "[bridge]") {
  TempDir d;
  CHECK(read_password_file(d.write("p1", "s3cret\n", 0600)) == "s3cret");
  CHECK(read_password_file(d.write("p2", "s3cret\r\nignored\n", 0640)) == "s3cret");
  CHECK(read_password_file(d.write("p3", "no newline", 0600)) == "no newline");
  const std::string world = d.write("p4", "x\n", 0644);
  CHECK_THAT(error_of([&] { read_password_file(world); }),
             Catch::Contains(world) && Catch::Contains("readable or writable by others") && Catch::Contains("0644"));
  const std::string empty = d.write("p5", "\n", 0600);
  CHECK_THAT(error_of([&] { read_password_file(empty); }), Catch::Contains(empty) && Catch::Contains("empty"));
  CHECK_THAT(error_of([&] { read_password_file((d.dir / "missing").string()); }),
             Catch::Contains("missing") && Catch::Contains("No such file"));
}

TEST_CASE("mqtt: section: defaults, every key, and bad values named by file, line and key", "[bridge][config]") {
  const std::string base = twelve_sensors();
  SECTION("absent: defaults") {
    const Config c = parse_config(base, "u.yaml");
    CHECK(c.mqtt.host == "localhost");
    CHECK(c.mqtt.port == 0);
    CHECK(c.mqtt.topic_prefix == "gfimu");
    CHECK(c.mqtt.unit.empty());
    CHECK(c.mqtt.qos == 0);
    CHECK_FALSE(c.mqtt.tls);
  }
  SECTION("every key") {
    const Config c = parse_config(base +
                                      "mqtt:\n  host: broker.example\n  port: 8884\n  unit: rig-7\n"
                                      "  topic_prefix: site1/gfimu\n  rate: 25\n  qos: 1\n"
                                      "  tls: {ca: /c/ca.pem, cert: /c/c.pem, key: /c/c.key}\n"
                                      "  username: rig7\n  password_file: /etc/gfimu/mqtt.pass\n  keepalive: 30\n",
                                  "u.yaml");
    CHECK(c.mqtt.host == "broker.example");
    CHECK(c.mqtt.port == 8884);
    CHECK(c.mqtt.unit == "rig-7");
    CHECK(c.mqtt.topic_prefix == "site1/gfimu");
    CHECK(c.mqtt.rate == 25);
    CHECK(c.mqtt.qos == 1);
    REQUIRE(c.mqtt.tls);
    CHECK(c.mqtt.tls->ca == "/c/ca.pem");
    CHECK(c.mqtt.tls->key == "/c/c.key");
    CHECK(c.mqtt.username == "rig7");
    CHECK(c.mqtt.password_file == "/etc/gfimu/mqtt.pass");
    CHECK(c.mqtt.keepalive == 30);
  }
  const auto err = [&](const std::string& section) {
    return error_of([&] { parse_config(base + "mqtt:\n" + section, "u.yaml"); });
  };
  CHECK_THAT(err("  qos: 3\n"), Catch::StartsWith("u.yaml:") && Catch::Contains("key 'mqtt.qos'"));
  CHECK_THAT(err("  port: 0\n"), Catch::Contains("key 'mqtt.port'"));
  CHECK_THAT(err("  rate: -1\n"), Catch::Contains("key 'mqtt.rate'"));
  CHECK_THAT(err("  unit: a/b\n"), Catch::Contains("key 'mqtt.unit'") && Catch::Contains("one topic level"));
  CHECK_THAT(err("  unit: a+\n"), Catch::Contains("key 'mqtt.unit'") && Catch::Contains("wildcards"));
  CHECK_THAT(err("  topic_prefix: a//b\n"), Catch::Contains("key 'mqtt.topic_prefix'"));
  CHECK_THAT(err("  topic_prefix: gfimu/#\n"), Catch::Contains("key 'mqtt.topic_prefix'"));
  CHECK_THAT(err("  password_file: /p\n"), Catch::Contains("key 'mqtt.password_file'") && Catch::Contains("username"));
  CHECK_THAT(err("  tls: {cert: /c.pem}\n"), Catch::Contains("key 'mqtt.tls.ca'"));
  CHECK_THAT(err("  tls: {ca: /ca.pem, cert: /c.pem}\n"), Catch::Contains("key 'mqtt.tls.key'"));
  CHECK_THAT(err("  keepalive: 1\n"), Catch::Contains("key 'mqtt.keepalive'"));
  CHECK_THAT(err("  hots: x\n"), Catch::Contains("key 'mqtt.hots'") && Catch::Contains("unknown key"));
  // The line of the offending value: "mqtt:" is the line after the sensors.
  const auto lines = static_cast<int>(std::count(base.begin(), base.end(), '\n'));
  CHECK_THAT(err("  host: h\n  qos: 7\n"), Catch::Contains("u.yaml:" + std::to_string(lines + 3) + ":"));
}
