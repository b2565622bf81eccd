// Shared by the fuzz harnesses (tests/fuzz/*_fuzz.cc). Each harness defines libFuzzer's
// LLVMFuzzerTestOneInput and FuzzSeeds() (valid inputs to start from). The same source builds
// two ways (tests/fuzz/CMakeLists.txt): with clang's libFuzzer (-DSCFL_FUZZ=ON, coverage-guided,
// the 1,000,000-iteration runs of scripts/fuzz.sh) and, in the main g++ build, with
// standalone_main.cc (the seeds plus a bounded count of random mutations; ctest label `fuzz`).
// A harness aborts (a crash) when a conversion or a service breaks a property it promises: an
// exception escaping, a refused request that changed the state, a round trip that differs.
#ifndef SCFL_TESTS_FUZZ_FUZZ_UTIL_H_
#define SCFL_TESTS_FUZZ_FUZZ_UTIL_H_

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "absl/status/status.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);
std::vector<std::string> FuzzSeeds();

namespace scfl::fuzz {

// The input split into a selector byte (which RPC / conversion) and the rest (a serialized proto).
struct Input {
  uint8_t selector = 0;
  std::string body;
};
inline Input Split(const uint8_t* data, size_t size) {
  Input in;
  if (size == 0) return in;
  in.selector = data[0];
  in.body.assign(reinterpret_cast<const char*>(data) + 1, size - 1);
  return in;
}
inline std::string Join(uint8_t selector, const std::string& body) {
  return std::string(1, static_cast<char>(selector)) + body;
}

// Aborts with `what` when `ok` is false (a property broken: libFuzzer reports it as a crash).
inline void Require(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "fuzz property broken: %s\n", what);
    std::abort();
  }
}

// A refused request is fine; what is not: a status code outside the documented ones (UNKNOWN /
// INTERNAL / a crash-like code means a bug behind the validation).
inline void RequireDocumentedCode(const absl::Status& s, const char* rpc) {
  switch (s.code()) {
    case absl::StatusCode::kOk:
    case absl::StatusCode::kInvalidArgument:
    case absl::StatusCode::kFailedPrecondition:
    case absl::StatusCode::kOutOfRange:
    case absl::StatusCode::kDeadlineExceeded:
    case absl::StatusCode::kResourceExhausted:
    case absl::StatusCode::kAborted:
      return;
    default:
      std::fprintf(stderr, "%s: undocumented status %s: %s\n", rpc,
                   std::string(absl::StatusCodeToString(s.code())).c_str(),
                   std::string(s.message()).c_str());
      std::abort();
  }
}

}  // namespace scfl::fuzz

#ifdef SCFL_LIBFUZZER
#include <filesystem>
#include <fstream>
// libFuzzer calls this before it reads its corpus: the first corpus folder on the command line,
// when empty, gets the harness's seeds (so `fuzz_NAME DIR` starts from valid requests).
extern "C" int LLVMFuzzerInitialize(int* argc, char*** argv) {
  for (int i = 1; i < *argc; ++i) {
    const char* a = (*argv)[i];
    if (a[0] == '-') continue;
    std::error_code ec;
    if (!std::filesystem::is_directory(a, ec) || !std::filesystem::is_empty(a, ec)) break;
    const std::vector<std::string> seeds = FuzzSeeds();
    for (size_t k = 0; k < seeds.size(); ++k) {
      std::ofstream(std::string(a) + "/seed-" + std::to_string(k), std::ios::binary) << seeds[k];
    }
    break;
  }
  return 0;
}
#endif

#endif  // SCFL_TESTS_FUZZ_FUZZ_UTIL_H_
