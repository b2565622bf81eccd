// The generic YAML field engine of the run config (core/experiment/config.cc): a Reader that
// walks a YAML map at a dotted path with typed, range-checked accessors (every key it is asked for
// is known; the rest are reported as unknown) and a Writer with the same accessors that emits
// them, so that one description of the fields (the Visit* tables of config.cc) is read, checked
// and written in one place; and the editing of a document tree by "a.b.c=value" overrides.
// Errors name the dotted key: "training.epochs: expected an integer, got a list".
#ifndef SCFL_CORE_EXPERIMENT_YAML_FIELDS_H_
#define SCFL_CORE_EXPERIMENT_YAML_FIELDS_H_

#include <charconv>
#include <functional>
#include <cmath>
#include <limits>
#include <set>
#include <sstream>
#include <string>
#include <string_view>
#include <system_error>
#include <vector>

#include <Eigen/Core>
#include <yaml-cpp/yaml.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace scfl::experiment::yaml_fields {

constexpr double kInf = std::numeric_limits<double>::infinity();

inline absl::Status Bad(const std::string& key, absl::string_view why) {
  return absl::InvalidArgumentError(absl::StrCat(key, ": ", why));
}

inline std::string JoinKey(const std::string& parent, absl::string_view key) {
  return parent.empty() ? std::string(key) : absl::StrCat(parent, ".", key);
}

// A decimal form that reads back as the same double: the shortest round-trip digits (std::to_chars),
// in fixed notation unless scientific is much shorter ("0.0001", "2e9", "1e-300", "120").
inline std::string FormatDouble(double v) {
  char buf[512];
  auto r = std::to_chars(buf, buf + sizeof(buf), v, std::chars_format::fixed);
  const std::string fixed = r.ec == std::errc() ? std::string(buf, r.ptr) : "";
  r = std::to_chars(buf, buf + sizeof(buf), v, std::chars_format::scientific);
  std::string sci(buf, r.ptr);
  // "2e+09" -> "2e9", "1e-04" -> "1e-4".
  if (const size_t e = sci.find('e'); e != std::string::npos) {
    std::string exp = sci.substr(e + 1);
    const bool negative = exp[0] == '-';
    if (exp[0] == '+' || exp[0] == '-') exp.erase(0, 1);
    exp.erase(0, std::min(exp.find_first_not_of('0'), exp.size() - 1));
    sci = absl::StrCat(sci.substr(0, e), "e", negative ? "-" : "", exp);
  }
  return !fixed.empty() && fixed.size() <= sci.size() + 3 ? fixed : sci;
}

// A numeric range [lo, hi], either end open or infinite. Values must also be finite.
struct Range {
  double lo = -kInf, hi = kInf;
  bool lo_open = false, hi_open = false;

  // Returns "" when v is inside, else "must be ... (got v)".
  std::string Check(double v) const {
    const bool below = lo_open ? !(v > lo) : !(v >= lo);
    const bool above = hi_open ? !(v < hi) : !(v <= hi);
    if (!below && !above) return "";
    std::string want;
    if (hi == kInf) {
      want = absl::StrCat(lo_open ? "> " : ">= ", FormatDouble(lo));
    } else if (lo == -kInf) {
      want = absl::StrCat(hi_open ? "< " : "<= ", FormatDouble(hi));
    } else {
      want = absl::StrCat("in ", lo_open ? "(" : "[", FormatDouble(lo), ", ", FormatDouble(hi),
                          hi_open ? ")" : "]");
    }
    return absl::StrCat("must be ", want, " (got ", FormatDouble(v), ")");
  }
};
constexpr Range kAny{};
constexpr Range kPositive{0.0, kInf, true, false};
constexpr Range kNonNegative{0.0, kInf, false, false};
constexpr Range kUnit{0.0, 1.0, false, false};
constexpr Range kUnitOpenBelow{0.0, 1.0, true, false};
constexpr Range Between(double lo, double hi) { return Range{lo, hi, false, false}; }

// A string check: returns "" when the value is fine, else why not.
using StringCheck = std::function<std::string(const std::string&)>;

template <class E>
struct EnumName {
  E value;
  const char* name;
};
inline std::string OrList(const std::vector<std::string>& names) {
  if (names.size() <= 1) return absl::StrJoin(names, "");
  return absl::StrCat(absl::StrJoin(names.begin(), names.end() - 1, ", "), " or ", names.back());
}

template <class E, size_t N>
inline std::string EnumNames(const EnumName<E> (&table)[N]) {
  std::vector<std::string> names;
  for (const auto& e : table) names.push_back(e.name);
  return OrList(names);
}

inline std::string NotEmpty(const std::string& s) { return s.empty() ? "must not be empty" : ""; }

// ---------------------------------------------------------------------------------------------
// Reader: one YAML map at a dotted path. Every accessor marks its key as known; Finish() reports the
// keys nobody asked for. The first error is kept in *status and every later call is a no-op, so a
// Visit* function needs no error plumbing.

// The YAML kind of a node, for "expected X, got Y" messages.
inline std::string Describe(const YAML::Node& n) {
  if (n.IsNull()) return "an empty value";
  if (n.IsSequence()) return "a list";
  if (n.IsMap()) return "a map";
  if (n.Tag() == "!") return absl::StrCat("the string \"", n.Scalar(), "\"");
  return n.Scalar();
}

// A quoted scalar ('5', "5") is a string, never a number.
inline bool IsPlainScalar(const YAML::Node& n) { return n.IsScalar() && n.Tag() != "!"; }

// Parses a YAML number (optional leading '+'). Returns false unless the whole text is consumed.
template <class T>
inline bool ParseNumber(std::string_view text, T* out) {
  if (!text.empty() && text.front() == '+') text.remove_prefix(1);
  if (text.empty() || text.front() == '+' || text.front() == ' ') return false;
  const auto r = std::from_chars(text.data(), text.data() + text.size(), *out);
  return r.ec == std::errc() && r.ptr == text.data() + text.size();
}

class Reader {
 public:
  Reader(const YAML::Node& node, std::string path, absl::Status* status)
      : node_(node), path_(std::move(path)), status_(status) {
    if (ok() && !node_.IsMap() && !node_.IsNull()) {
      Fail(path_.empty() ? "(document)" : path_, absl::StrCat("expected a map, got ", Describe(node_)));
    }
  }

  bool ok() const { return status_->ok(); }
  const std::string& path() const { return path_; }
  absl::Status* status() const { return status_; }

  void Fail(const std::string& key, absl::string_view why) {
    if (ok()) *status_ = Bad(key, why);
  }

  // Returns the value of `key` (marking it known), or an undefined node when it is absent or an
  // error is pending.
  YAML::Node Find(const char* key) {
    known_.insert(key);
    if (!ok() || !node_.IsMap()) return YAML::Node(YAML::NodeType::Undefined);
    for (auto it = node_.begin(); it != node_.end(); ++it) {
      if (it->first.IsScalar() && it->first.Scalar() == key) return it->second;
    }
    return YAML::Node(YAML::NodeType::Undefined);
  }

  void Int(const char* key, int& v, Range r) {
    const YAML::Node n = Find(key);
    if (n.IsDefined()) ReadInt(n, JoinKey(path_, key), v, r);
  }
  void Uint64(const char* key, uint64_t& v) {
    const YAML::Node n = Find(key);
    if (!n.IsDefined()) return;
    const std::string k = JoinKey(path_, key);
    uint64_t x = 0;
    if (!IsPlainScalar(n) || !ParseNumber(n.Scalar(), &x)) {
      return Fail(k, absl::StrCat("expected an unsigned integer, got ", Describe(n)));
    }
    v = x;
  }
  void Double(const char* key, double& v, Range r) {
    const YAML::Node n = Find(key);
    if (n.IsDefined()) ReadDouble(n, JoinKey(path_, key), v, r);
  }
  // true or false, unquoted (YAML 1.2 core schema; not yes / no / on / off).
  void Bool(const char* key, bool& v) {
    const YAML::Node n = Find(key);
    if (!n.IsDefined()) return;
    const std::string k = JoinKey(path_, key);
    if (IsPlainScalar(n) && n.Scalar() == "true") {
      v = true;
    } else if (IsPlainScalar(n) && n.Scalar() == "false") {
      v = false;
    } else {
      Fail(k, absl::StrCat("expected true or false, got ", Describe(n)));
    }
  }
  void String(const char* key, std::string& v, const StringCheck& check) {
    const YAML::Node n = Find(key);
    if (!n.IsDefined()) return;
    const std::string k = JoinKey(path_, key);
    if (!n.IsScalar()) return Fail(k, absl::StrCat("expected a string, got ", Describe(n)));
    if (check) {
      if (std::string why = check(n.Scalar()); !why.empty()) return Fail(k, why);
    }
    v = n.Scalar();
  }
  template <class E, size_t N>
  void Enum(const char* key, E& v, const EnumName<E> (&table)[N], const char* what) {
    const YAML::Node n = Find(key);
    if (!n.IsDefined()) return;
    const std::string k = JoinKey(path_, key);
    if (!n.IsScalar()) return Fail(k, absl::StrCat("expected a ", what, " name, got ", Describe(n)));
    for (const auto& e : table) {
      if (n.Scalar() == e.name) {
        v = e.value;
        return;
      }
    }
    Fail(k, absl::StrCat("unknown ", what, " \"", n.Scalar(), "\" (expected ", EnumNames(table), ")"));
  }
  // A list of integers of any length (hidden widths).
  void IntList(const char* key, std::vector<int>& v, Range r) {
    const YAML::Node n = Find(key);
    if (!n.IsDefined()) return;
    const std::string k = JoinKey(path_, key);
    if (!n.IsSequence()) return Fail(k, absl::StrCat("expected a list of integers, got ", Describe(n)));
    std::vector<int> out(n.size());
    for (size_t i = 0; i < n.size() && ok(); ++i) ReadInt(n[i], JoinKey(k, std::to_string(i)), out[i], r);
    if (ok()) v = std::move(out);
  }
  // A list of exactly Rows numbers.
  template <int Rows>
  void Vector(const char* key, Eigen::Matrix<double, Rows, 1>& v, Range r) {
    const YAML::Node n = Find(key);
    if (n.IsDefined()) ReadFixed<Rows>(n, JoinKey(path_, key), v, r);
  }
  // A list of [x, y] pairs of any length.
  void Points(const char* key, std::vector<Eigen::Vector2d>& v) {
    const YAML::Node n = Find(key);
    if (!n.IsDefined()) return;
    const std::string k = JoinKey(path_, key);
    if (!n.IsSequence()) return Fail(k, absl::StrCat("expected a list of [x, y], got ", Describe(n)));
    std::vector<Eigen::Vector2d> out(n.size());
    for (size_t i = 0; i < n.size() && ok(); ++i) {
      ReadFixed<2>(n[i], JoinKey(k, std::to_string(i)), out[i], kAny);
    }
    if (ok()) v = std::move(out);
  }
  // A nested map: body(Reader&) reads its fields, then its unknown keys are reported.
  template <class F>
  void Map(const char* key, F&& body) {
    const YAML::Node n = Find(key);
    if (!n.IsDefined() || !ok()) return;
    Reader sub(n, JoinKey(path_, key), status_);
    body(sub);
    sub.Finish();
  }

  // Reports a duplicated key or a key no accessor asked for.
  void Finish() {
    if (!ok() || !node_.IsMap()) return;
    std::set<std::string> seen;
    for (auto it = node_.begin(); it != node_.end(); ++it) {
      if (!it->first.IsScalar()) {
        return Fail(path_.empty() ? "(document)" : path_, "a key must be a plain name");
      }
      const std::string& key = it->first.Scalar();
      const std::string k = JoinKey(path_, key);
      if (!seen.insert(key).second) return Fail(k, "duplicate key");
      if (!known_.count(key)) return Fail(k, "unknown key");
    }
  }

 private:
  void ReadInt(const YAML::Node& n, const std::string& k, int& v, Range r) {
    if (!ok()) return;
    int64_t x = 0;
    if (!IsPlainScalar(n) || !ParseNumber(n.Scalar(), &x)) {
      return Fail(k, absl::StrCat("expected an integer, got ", Describe(n)));
    }
    if (x < std::numeric_limits<int>::min() || x > std::numeric_limits<int>::max()) {
      return Fail(k, absl::StrCat("integer out of range (got ", x, ")"));
    }
    if (std::string why = r.Check(static_cast<double>(x)); !why.empty()) return Fail(k, why);
    v = static_cast<int>(x);
  }
  void ReadDouble(const YAML::Node& n, const std::string& k, double& v, Range r) {
    if (!ok()) return;
    double x = 0;
    if (!IsPlainScalar(n) || !ParseNumber(n.Scalar(), &x)) {
      return Fail(k, absl::StrCat("expected a number, got ", Describe(n)));
    }
    if (!std::isfinite(x)) return Fail(k, absl::StrCat("must be finite (got ", n.Scalar(), ")"));
    if (std::string why = r.Check(x); !why.empty()) return Fail(k, why);
    v = x;
  }
  template <int Rows>
  void ReadFixed(const YAML::Node& n, const std::string& k, Eigen::Matrix<double, Rows, 1>& v,
                 Range r) {
    if (!ok()) return;
    if (!n.IsSequence()) {
      return Fail(k, absl::StrCat("expected a list of ", Rows, " numbers, got ", Describe(n)));
    }
    if (n.size() != static_cast<size_t>(Rows)) {
      return Fail(k, absl::StrCat("expected a list of ", Rows, " numbers, got ", n.size(),
                                  n.size() == 1 ? " entry" : " entries"));
    }
    Eigen::Matrix<double, Rows, 1> out;
    for (int i = 0; i < Rows && ok(); ++i) ReadDouble(n[i], JoinKey(k, std::to_string(i)), out[i], r);
    if (ok()) v = out;
  }

  YAML::Node node_;
  std::string path_;
  absl::Status* status_;
  std::set<std::string> known_;
};

// ---------------------------------------------------------------------------------------------
// Writer: the same accessors, emitting every field (checks ignored).

// Whether a string can be written unquoted and read back as the same string.
inline bool PlainSafe(const std::string& s) {
  if (s.empty()) return false;
  if (!absl::ascii_isalpha(s[0]) && s[0] != '_') return false;
  for (char c : s) {
    if (!absl::ascii_isalnum(c) && c != '_' && c != '-') return false;
  }
  static const std::set<std::string> kReserved = {"null", "true", "false", "yes", "no",
                                                  "on",   "off",  "y",     "n"};
  return !kReserved.count(absl::AsciiStrToLower(s));
}

class Writer {
 public:
  explicit Writer(YAML::Emitter& out) : out_(out) {}
  YAML::Emitter& out() { return out_; }

  void Int(const char* key, const int& v, Range) { out_ << YAML::Key << key << YAML::Value << v; }
  void Uint64(const char* key, const uint64_t& v) {
    out_ << YAML::Key << key << YAML::Value << std::to_string(v);
  }
  void Double(const char* key, const double& v, Range) {
    out_ << YAML::Key << key << YAML::Value << FormatDouble(v);
  }
  void Bool(const char* key, const bool& v) {
    out_ << YAML::Key << key << YAML::Value << v;  // true / false
  }
  void String(const char* key, const std::string& v, const StringCheck&) {
    out_ << YAML::Key << key << YAML::Value;
    if (PlainSafe(v)) {
      out_ << v;
    } else {
      out_ << YAML::DoubleQuoted << v;
    }
  }
  template <class E, size_t N>
  void Enum(const char* key, const E& v, const EnumName<E> (&table)[N], const char*) {
    for (const auto& e : table) {
      if (e.value == v) out_ << YAML::Key << key << YAML::Value << e.name;
    }
  }
  void IntList(const char* key, const std::vector<int>& v, Range) {
    out_ << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginSeq;
    for (int x : v) out_ << x;
    out_ << YAML::EndSeq;
  }
  template <int Rows>
  void Vector(const char* key, const Eigen::Matrix<double, Rows, 1>& v, Range) {
    out_ << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginSeq;
    for (int i = 0; i < Rows; ++i) out_ << FormatDouble(v[i]);
    out_ << YAML::EndSeq;
  }
  void Points(const char* key, const std::vector<Eigen::Vector2d>& v) {
    out_ << YAML::Key << key << YAML::Value << YAML::Flow << YAML::BeginSeq;
    for (const Eigen::Vector2d& p : v) {
      out_ << YAML::Flow << YAML::BeginSeq << FormatDouble(p.x()) << FormatDouble(p.y())
           << YAML::EndSeq;
    }
    out_ << YAML::EndSeq;
  }
  template <class F>
  void Map(const char* key, F&& body) {
    out_ << YAML::Key << key << YAML::Value << YAML::BeginMap;
    body(*this);
    out_ << YAML::EndMap;
  }

 private:
  YAML::Emitter& out_;
};

// Parses one YAML document (none: a null node). Errors: InvalidArgument with the line and column.
absl::StatusOr<YAML::Node> ParseYaml(std::string_view text);

// Applies one "a.b.c=value" to the document tree `root` (edited in place). `defaults` is the tree
// of the default config: a list the document does not have starts from it.
absl::Status ApplyOverride(YAML::Node& root, const std::string& override,
                           const YAML::Node& defaults);

}  // namespace scfl::experiment::yaml_fields

#endif  // SCFL_CORE_EXPERIMENT_YAML_FIELDS_H_
