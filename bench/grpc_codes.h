// The names of gRPC status codes, for the tables of the load and hostile-input tools.
#ifndef SCFL_BENCH_GRPC_CODES_H_
#define SCFL_BENCH_GRPC_CODES_H_

#include <grpcpp/support/status.h>

namespace scfl::bench {

// "OK", "CANCELLED", ..., "UNAUTHENTICATED"; "?" for a value outside the 17 codes.
inline const char* CodeName(grpc::StatusCode c) {
  static const char* kNames[] = {"OK", "CANCELLED", "UNKNOWN", "INVALID_ARGUMENT",
                                 "DEADLINE_EXCEEDED", "NOT_FOUND", "ALREADY_EXISTS",
                                 "PERMISSION_DENIED", "RESOURCE_EXHAUSTED", "FAILED_PRECONDITION",
                                 "ABORTED", "OUT_OF_RANGE", "UNIMPLEMENTED", "INTERNAL",
                                 "UNAVAILABLE", "DATA_LOSS", "UNAUTHENTICATED"};
  const int i = static_cast<int>(c);
  return i >= 0 && i < 17 ? kNames[i] : "?";
}

}  // namespace scfl::bench

#endif  // SCFL_BENCH_GRPC_CODES_H_
