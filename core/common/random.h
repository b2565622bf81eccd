// Deterministic random streams. Every stochastic part of the platform draws from an Rng made by
// Rng::Stream(run_seed, "stream name"), so a run seed fixes every trajectory, independent of the order
// in which components are built or messages arrive (ARCHITECTURE principle 7).
//
// The generator is xoshiro256** seeded through splitmix64; the distributions are our own (not
// std::normal_distribution, whose output is implementation-defined), so results are bit-identical
// across standard libraries.
#ifndef SCFL_CORE_COMMON_RANDOM_H_
#define SCFL_CORE_COMMON_RANDOM_H_

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <numbers>
#include <optional>
#include <string>
#include <string_view>

namespace scfl {

class Rng {
 public:
  using result_type = uint64_t;

  explicit Rng(uint64_t seed = 0) { Seed(seed); }

  // The stream named `name` of run `run_seed`. Same arguments, same stream; different names give
  // statistically independent streams.
  static Rng Stream(uint64_t run_seed, std::string_view name) {
    uint64_t h = 1469598103934665603ULL;  // FNV-1a 64 of the name
    for (unsigned char c : name) {
      h ^= c;
      h *= 1099511628211ULL;
    }
    uint64_t s = run_seed;
    return Rng(SplitMix(s) ^ h);
  }

  // A child stream, e.g. Stream(seed, "env").Child(episode).
  Rng Child(uint64_t index) const {
    uint64_t s = s_[0] ^ (index * 0x9E3779B97F4A7C15ULL + 0xD1B54A32D192ED03ULL);
    return Rng(SplitMix(s) ^ s_[3]);
  }

  void Seed(uint64_t seed) {
    uint64_t s = seed;
    for (auto& w : s_) w = SplitMix(s);
    has_spare_ = false;
  }

  static constexpr uint64_t min() { return 0; }
  static constexpr uint64_t max() { return std::numeric_limits<uint64_t>::max(); }

  uint64_t operator()() { return Next(); }

  // The generator's whole state (the four xoshiro words and the Normal() spare) as kStateBytes
  // bytes: "rng1", the words and the spare's IEEE-754 bits little-endian, then one byte
  // has_spare. Load(Save()) continues the stream exactly where it was (resume,
  // core/experiment/resume.h).
  static constexpr size_t kStateBytes = 4 + 4 * 8 + 8 + 1;
  std::string Save() const {
    std::string out = "rng1";
    for (uint64_t w : s_) AppendLe(&out, w);
    uint64_t bits;
    std::memcpy(&bits, &spare_, sizeof bits);
    AppendLe(&out, bits);
    out.push_back(has_spare_ ? 1 : 0);
    return out;
  }
  // The generator Save() wrote, or nullopt for bytes that are not one (wrong size or tag, a
  // has_spare byte other than 0 / 1, the all-zero state xoshiro never leaves).
  static std::optional<Rng> Load(std::string_view bytes) {
    if (bytes.size() != kStateBytes || bytes.substr(0, 4) != "rng1") return std::nullopt;
    Rng r;
    for (int i = 0; i < 4; ++i) r.s_[i] = ReadLe(bytes.substr(4 + 8 * i, 8));
    const uint64_t bits = ReadLe(bytes.substr(36, 8));
    std::memcpy(&r.spare_, &bits, sizeof bits);
    const unsigned char flag = static_cast<unsigned char>(bytes[44]);
    if (flag > 1 || (r.s_[0] | r.s_[1] | r.s_[2] | r.s_[3]) == 0) return std::nullopt;
    r.has_spare_ = flag == 1;
    return r;
  }
  bool operator==(const Rng& o) const {
    return std::memcmp(s_, o.s_, sizeof s_) == 0 && has_spare_ == o.has_spare_ &&
           (!has_spare_ || std::memcmp(&spare_, &o.spare_, sizeof spare_) == 0);
  }

  uint64_t Next() {
    const uint64_t result = Rotl(s_[1] * 5, 7) * 9;
    const uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = Rotl(s_[3], 45);
    return result;
  }

  // Uniform in [0, 1), 53 random bits.
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }
  // Uniform in [lo, hi).
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // Uniform integer in [0, n), n > 0 (Lemire's unbiased method).
  uint64_t UniformInt(uint64_t n) {
    __uint128_t m = static_cast<__uint128_t>(Next()) * n;
    uint64_t l = static_cast<uint64_t>(m);
    if (l < n) {
      const uint64_t t = (0 - n) % n;
      while (l < t) {
        m = static_cast<__uint128_t>(Next()) * n;
        l = static_cast<uint64_t>(m);
      }
    }
    return static_cast<uint64_t>(m >> 64);
  }
  // Standard normal (Marsaglia polar method).
  double Normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u, v, s;
    do {
      u = 2.0 * Uniform() - 1.0;
      v = 2.0 * Uniform() - 1.0;
      s = u * u + v * v;
    } while (s >= 1.0 || s == 0.0);
    const double f = std::sqrt(-2.0 * std::log(s) / s);
    spare_ = v * f;
    has_spare_ = true;
    return u * f;
  }
  double Normal(double mean, double stddev) { return mean + stddev * Normal(); }
  // Poisson(lambda), exact: Knuth's multiplication method for lambda <= 30; larger lambda is split
  // into halves (a sum of independent Poissons is Poisson).
  uint64_t Poisson(double lambda) {
    if (lambda <= 0.0) return 0;
    if (lambda > 30.0) {
      const uint64_t a = Poisson(lambda / 2.0);
      return a + Poisson(lambda / 2.0);
    }
    const double l = std::exp(-lambda);
    uint64_t k = 0;
    double p = Uniform();
    while (p > l) {
      ++k;
      p *= Uniform();
    }
    return k;
  }

 private:
  static void AppendLe(std::string* out, uint64_t v) {
    for (int i = 0; i < 8; ++i) out->push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
  }
  static uint64_t ReadLe(std::string_view b) {
    uint64_t v = 0;
    for (int i = 0; i < 8; ++i) v |= static_cast<uint64_t>(static_cast<unsigned char>(b[i])) << (8 * i);
    return v;
  }
  static uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  static uint64_t SplitMix(uint64_t& x) {
    uint64_t z = (x += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
  }

  uint64_t s_[4];
  bool has_spare_ = false;
  double spare_ = 0.0;
};

}  // namespace scfl

#endif  // SCFL_CORE_COMMON_RANDOM_H_
