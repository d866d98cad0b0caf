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

// CSV for gfimuctl watch --csv.
const char* state_csv_header();  // "t,seq,ax,...,sd_dwz,flags\n"
// One CSV row from a STATE line; false if the line is not a well-formed STATE.
bool state_csv_row(std::string_view line, std::string& out);

}  // namespace gfimu::daemon
