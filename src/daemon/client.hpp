// The client side of the protocol, for gfimuctl and the tests: connect, send a request
// line, read reply lines, and turn STATE lines into CSV rows.
// Threading: one Client per thread. Errors: ClientError with a message meant for the
// user ("cannot connect to PATH: ... (is gfimud running?)").
#pragma once

#include "daemon/fd.hpp"

#include <array>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>

namespace gfimu::daemon {

class ClientError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Client {
 public:
  explicit Client(const std::string& socket_path);
  void send_line(std::string_view line);
  // The next line without its newline; nullopt on timeout (timeout_ms < 0: wait forever).
  // Throws ClientError when the daemon closes the connection.
  std::optional<std::string> read_line(int timeout_ms);

 private:
  Fd fd_;
  std::string path_;
  std::string buf_;
};

// The "class" of a protocol line ("" when there is none).
std::string message_class(std::string_view line);
// A string member of a protocol line (for ERROR's "message"), unescaped only for \" and \\.
std::string string_member(std::string_view line, std::string_view key);

// CSV for gfimuctl watch --csv: the columns of gfimu-replay's estimate CSV with the
// sample counter after t (t,seq,ax,...,sd_dwz,flags,p_sign_w*,q*,roll,pitch,yaw,yaw_std,nis),
// then, with `smoothed`, the fixed-lag smoothed state as s_seq,s_t,s_ax,...,s_sd_dwz.
std::string state_csv_header(bool smoothed);
// Whether a STATE line carries the "smoothed" member (the daemon runs smoothing.lag > 0).
bool state_has_smoothed(std::string_view line);
// One CSV row from a STATE line; false if the line is not a well-formed STATE. With
// `smoothed`, a STATE whose "smoothed" is null or absent gets empty smoothed fields.
bool state_csv_row(std::string_view line, std::string& out, bool smoothed = false);

}  // namespace gfimu::daemon
