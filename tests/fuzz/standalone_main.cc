// The driver of a fuzz harness in the g++ build (no libFuzzer): runs every seed (FuzzSeeds() and
// the files given), then --runs random mutations of them (bit flips, byte sets, inserts, deletes,
// splices, interesting integers), seeded by --seed, and reports the count. A crash aborts the
// process (ctest fails); a hang is caught by the ctest timeout. --write-seeds DIR writes the
// seeds as files (the corpus scripts/fuzz.sh starts the libFuzzer build from).
//   NAME_replay [--runs N] [--seed S] [--max-len L] [--write-seeds DIR] [--save-last F] [FILE...]
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <random>

#include "tests/fuzz/fuzz_util.h"

namespace {

std::string Mutate(const std::vector<std::string>& pool, std::mt19937_64& rng, size_t max_len) {
  std::string s = pool[rng() % pool.size()];
  const int edits = 1 + static_cast<int>(rng() % 8);
  for (int e = 0; e < edits; ++e) {
    const size_t n = s.size();
    switch (rng() % 7) {
      case 0:  // flip a bit
        if (n > 0) s[rng() % n] ^= static_cast<char>(1u << (rng() % 8));
        break;
      case 1:  // set a byte
        if (n > 0) s[rng() % n] = static_cast<char>(rng());
        break;
      case 2:  // insert bytes
        s.insert(n == 0 ? 0 : rng() % (n + 1), std::string(1 + rng() % 8, static_cast<char>(rng())));
        break;
      case 3:  // delete a range
        if (n > 1) {
          const size_t at = rng() % n;
          s.erase(at, 1 + rng() % std::min<size_t>(16, n - at));
        }
        break;
      case 4: {  // splice with another input
        const std::string& o = pool[rng() % pool.size()];
        if (!o.empty() && n > 0) s = s.substr(0, rng() % n) + o.substr(rng() % o.size());
        break;
      }
      case 5: {  // an interesting 4- or 8-byte value (0, -1, INT_MAX, a NaN, 1e308)
        static const uint64_t kValues[] = {0, ~0ull, 0x7fffffffull, 0x80000000ull,
                                           0x7ff8000000000000ull, 0x7fe1ccf385ebc8a0ull,
                                           0xfff0000000000000ull};
        if (n >= 8) {
          const uint64_t v = kValues[rng() % std::size(kValues)];
          std::memcpy(&s[rng() % (n - 7)], &v, (rng() % 2) ? 8 : 4);
        }
        break;
      }
      default:  // duplicate a chunk (repeated fields grow)
        if (n > 0) {
          const size_t at = rng() % n;
          s.insert(at, s.substr(at, 1 + rng() % std::min<size_t>(64, n - at)));
        }
    }
  }
  if (s.size() > max_len) s.resize(max_len);
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  long runs = 1000;
  uint64_t seed = 1;
  size_t max_len = 1 << 16;
  std::string write_seeds, save_last;
  std::vector<std::string> pool;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--runs" && i + 1 < argc) {
      runs = std::stol(argv[++i]);
    } else if (a == "--seed" && i + 1 < argc) {
      seed = std::stoull(argv[++i]);
    } else if (a == "--max-len" && i + 1 < argc) {
      max_len = std::stoul(argv[++i]);
    } else if (a == "--save-last" && i + 1 < argc) {  // each input before it runs (to find a crash)
      save_last = argv[++i];
    } else if (a == "--write-seeds" && i + 1 < argc) {
      write_seeds = argv[++i];
    } else {
      std::ifstream in(a, std::ios::binary);
      if (!in) {
        std::cerr << argv[0] << ": cannot read " << a << "\n";
        return 2;
      }
      pool.emplace_back(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }
  }
  for (std::string& s : FuzzSeeds()) pool.push_back(std::move(s));
  if (!write_seeds.empty()) {
    std::filesystem::create_directories(write_seeds);
    for (size_t i = 0; i < pool.size(); ++i) {
      std::ofstream(write_seeds + "/seed-" + std::to_string(i), std::ios::binary) << pool[i];
    }
    std::cout << "wrote " << pool.size() << " seeds to " << write_seeds << "\n";
    return 0;
  }
  if (pool.empty()) pool.emplace_back();
  const auto start = std::chrono::steady_clock::now();
  for (const std::string& s : pool) {
    LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(s.data()), s.size());
  }
  std::mt19937_64 rng(seed);
  for (long r = 0; r < runs; ++r) {
    const std::string s = Mutate(pool, rng, max_len);
    if (!save_last.empty()) std::ofstream(save_last, std::ios::binary) << s;
    LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(s.data()), s.size());
  }
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << argv[0] << ": " << pool.size() << " seeds + " << runs
            << " mutations, 0 crashes, " << secs << " s\n";
  return 0;
}
