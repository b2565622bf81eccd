#include "core/nn/serialize.h"

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>

#include "absl/strings/str_format.h"

namespace scfl::nn {
namespace {

constexpr unsigned char kMagic = 0xA5;
constexpr char kTagScalar = 'd';
constexpr char kTagInt = 'i';
constexpr char kTagVector = 'v';
constexpr char kTagString = 's';

void AppendU64(std::string* out, uint64_t x) {
  char bytes[8];
  for (int i = 0; i < 8; ++i) bytes[i] = static_cast<char>((x >> (8 * i)) & 0xFF);
  out->append(bytes, 8);
}

uint64_t DecodeU64(const char* p) {
  uint64_t x = 0;
  for (int i = 0; i < 8; ++i) x |= static_cast<uint64_t>(static_cast<unsigned char>(p[i])) << (8 * i);
  return x;
}

void AppendHeader(std::string* out, char tag) {
  out->push_back(static_cast<char>(kMagic));
  out->push_back(tag);
}

// Checks the item header at the front of `in` and returns the offset of its payload (2).
absl::Status CheckHeader(std::string_view in, char tag, const char* what) {
  if (in.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrFormat("Read%s: truncated input: %d bytes left, need a 2-byte item header", what,
                        in.size()));
  }
  if (static_cast<unsigned char>(in[0]) != kMagic) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "Read%s: bad magic byte 0x%02x (expected 0x%02x): not an item boundary", what,
        static_cast<unsigned char>(in[0]), kMagic));
  }
  if (in[1] != tag) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "Read%s: tag mismatch: expected '%c', found '%c'", what, tag, in[1]));
  }
  return absl::OkStatus();
}

absl::Status NeedBytes(std::string_view in, uint64_t need, const char* what) {
  if (in.size() < need) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "Read%s: truncated input: need %d bytes, %d left", what, need, in.size()));
  }
  return absl::OkStatus();
}

// Reads a header plus an 8-byte word; returns the word.
absl::StatusOr<uint64_t> ReadHeaderAndWord(std::string_view in, char tag, const char* what) {
  if (absl::Status s = CheckHeader(in, tag, what); !s.ok()) return s;
  if (absl::Status s = NeedBytes(in, 10, what); !s.ok()) return s;
  return DecodeU64(in.data() + 2);
}

// Reads a length-prefixed item: returns the count n and checks n * elem_size payload bytes follow.
absl::StatusOr<uint64_t> ReadCount(std::string_view in, char tag, uint64_t elem_size,
                                   const char* what) {
  absl::StatusOr<uint64_t> n = ReadHeaderAndWord(in, tag, what);
  if (!n.ok()) return n.status();
  const uint64_t available = (in.size() - 10) / elem_size;
  if (*n > available) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "Read%s: truncated input: header says %d elements, only %d present", what, *n, available));
  }
  return *n;
}

}  // namespace

void AppendScalar(std::string* out, double v) {
  AppendHeader(out, kTagScalar);
  AppendU64(out, std::bit_cast<uint64_t>(v));
}

void AppendInt(std::string* out, int64_t v) {
  AppendHeader(out, kTagInt);
  AppendU64(out, static_cast<uint64_t>(v));
}

void AppendVector(std::string* out, const Vector& v) {
  // Entries are stored as doubles whatever Scalar is: widening a float is exact, so a float vector
  // round-trips bit-exactly, and files written with double networks stay readable.
  AppendHeader(out, kTagVector);
  AppendU64(out, static_cast<uint64_t>(v.size()));
  out->reserve(out->size() + 8 * v.size());
  for (Eigen::Index i = 0; i < v.size(); ++i) {
    AppendU64(out, std::bit_cast<uint64_t>(static_cast<double>(v(i))));
  }
}

void AppendDoubles(std::string* out, const Eigen::VectorXd& v) {
  AppendHeader(out, kTagVector);
  AppendU64(out, static_cast<uint64_t>(v.size()));
  out->reserve(out->size() + 8 * v.size());
  for (Eigen::Index i = 0; i < v.size(); ++i) AppendU64(out, std::bit_cast<uint64_t>(v(i)));
}

void AppendString(std::string* out, std::string_view s) {
  AppendHeader(out, kTagString);
  AppendU64(out, s.size());
  out->append(s.data(), s.size());
}

absl::StatusOr<double> ReadScalar(std::string_view* in) {
  absl::StatusOr<uint64_t> bits = ReadHeaderAndWord(*in, kTagScalar, "Scalar");
  if (!bits.ok()) return bits.status();
  in->remove_prefix(10);
  return std::bit_cast<double>(*bits);
}

absl::StatusOr<int64_t> ReadInt(std::string_view* in) {
  absl::StatusOr<uint64_t> bits = ReadHeaderAndWord(*in, kTagInt, "Int");
  if (!bits.ok()) return bits.status();
  in->remove_prefix(10);
  return static_cast<int64_t>(*bits);
}

absl::StatusOr<Vector> ReadVector(std::string_view* in) {
  absl::StatusOr<uint64_t> n = ReadCount(*in, kTagVector, 8, "Vector");
  if (!n.ok()) return n.status();
  Vector v(static_cast<Eigen::Index>(*n));
  const char* p = in->data() + 10;
  for (uint64_t i = 0; i < *n; ++i) {
    const double x = std::bit_cast<double>(DecodeU64(p + 8 * i));
    // A finite double beyond the range of Scalar (float32) would silently become an infinity.
    if (std::isfinite(x) && std::abs(x) > static_cast<double>(std::numeric_limits<Scalar>::max())) {
      return absl::InvalidArgumentError(absl::StrFormat(
          "Vector entry %d = %g is outside the range of the networks' %d-bit scalars", i, x,
          8 * static_cast<int>(sizeof(Scalar))));
    }
    v(static_cast<Eigen::Index>(i)) = static_cast<Scalar>(x);
  }
  in->remove_prefix(10 + 8 * *n);
  return v;
}

absl::StatusOr<Eigen::VectorXd> ReadDoubles(std::string_view* in) {
  absl::StatusOr<uint64_t> n = ReadCount(*in, kTagVector, 8, "Vector");
  if (!n.ok()) return n.status();
  Eigen::VectorXd v(static_cast<Eigen::Index>(*n));
  const char* p = in->data() + 10;
  for (uint64_t i = 0; i < *n; ++i) {
    v(static_cast<Eigen::Index>(i)) = std::bit_cast<double>(DecodeU64(p + 8 * i));
  }
  in->remove_prefix(10 + 8 * *n);
  return v;
}

absl::StatusOr<Vector> ReadVectorOfSize(std::string_view* in, Eigen::Index n,
                                        std::string_view what) {
  absl::StatusOr<Vector> v = ReadVector(in);
  if (!v.ok()) return v.status();
  if (v->size() != n) {
    return absl::InvalidArgumentError(
        absl::StrFormat("%s has %d entries, expected %d", what, v->size(), n));
  }
  return v;
}

absl::StatusOr<std::string> ReadString(std::string_view* in) {
  absl::StatusOr<uint64_t> n = ReadCount(*in, kTagString, 1, "String");
  if (!n.ok()) return n.status();
  std::string s(in->substr(10, *n));
  in->remove_prefix(10 + *n);
  return s;
}

}  // namespace scfl::nn
