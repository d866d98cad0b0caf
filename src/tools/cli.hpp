// A minimal long-option parser for the tools: "--key value" and "--flag".
// Errors: UsageError (exit status 2 in the mains).
#pragma once

#include <cstdlib>
#include <map>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

namespace gfimu::cli {

class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class Args {
 public:
  // with_value: options that take a value; flags: options without one.
  Args(int argc, char** argv, const std::set<std::string>& with_value, const std::set<std::string>& flags) {
    for (int i = 1; i < argc; ++i) {
      std::string a = argv[i];
      if (a == "-h") a = "--help";
      if (a.rfind("--", 0) != 0) {
        positional_.push_back(a);
        continue;
      }
      std::string key = a.substr(2), value;
      const auto eq = key.find('=');
      const bool inline_value = eq != std::string::npos;
      if (inline_value) {
        value = key.substr(eq + 1);
        key = key.substr(0, eq);
      }
      if (flags.count(key)) {
        if (inline_value) throw UsageError("option --" + key + " takes no value");
        values_[key] = "1";
      } else if (with_value.count(key)) {
        if (!inline_value) {
          if (i + 1 >= argc) throw UsageError("option --" + key + " needs a value");
          value = argv[++i];
        }
        values_[key] = value;
      } else {
        throw UsageError("unknown option --" + key);
      }
    }
  }
  bool has(const std::string& k) const { return values_.count(k) > 0; }
  std::string get(const std::string& k, const std::string& def = "") const {
    const auto it = values_.find(k);
    return it == values_.end() ? def : it->second;
  }
  std::string required(const std::string& k) const {
    if (!has(k)) throw UsageError("missing --" + k);
    return get(k);
  }
  double number(const std::string& k, double def) const {
    if (!has(k)) return def;
    const std::string v = get(k);
    char* end = nullptr;
    const double d = std::strtod(v.c_str(), &end);
    if (v.empty() || *end != '\0') throw UsageError("--" + k + ": '" + v + "' is not a number");
    return d;
  }
  const std::vector<std::string>& positional() const { return positional_; }

 private:
  std::map<std::string, std::string> values_;
  std::vector<std::string> positional_;
};

}  // namespace gfimu::cli
