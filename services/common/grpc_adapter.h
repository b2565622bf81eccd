// The shared body of the three services' gRPC adapters (services/*/..._grpc.cc): forward a call
// to the service class, record it (Metrics::RecordRpc) and map its status (ToGrpc); and the loop
// of the bidirectional streams (one response per request).
#ifndef SCFL_SERVICES_COMMON_GRPC_ADAPTER_H_
#define SCFL_SERVICES_COMMON_GRPC_ADAPTER_H_

#include <chrono>
#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/support/sync_stream.h"
#include "services/common/channel_options.h"
#include "services/common/metrics.h"
#include "services/common/security.h"
#include "services/common/server.h"

namespace scfl::services {

// Seconds elapsed since `start`.
inline double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Runs `call` (returning absl::Status), records it as RPC `rpc` of `service` when `metrics` is
// not null, and returns its status for gRPC.
template <typename Call>
grpc::Status ForwardRpc(Metrics* metrics, std::string_view service, std::string_view rpc,
                        Call&& call) {
  const auto start = std::chrono::steady_clock::now();
  const absl::Status status = call();
  if (metrics != nullptr) metrics->RecordRpc(service, rpc, SecondsSince(start), status.code());
  return ToGrpc(status);
}

// A bidirectional stream of one response per request: every request read is answered with
// call(request, &response) (each recorded as one RPC) until the client closes the stream; an
// error ends the stream with that status, a client gone mid-write with CANCELLED. The stream is
// watched by StreamWatchdog::Global(): one that neither sends nor receives a message for its idle
// timeout is cancelled (the handler's thread is then free for other callers).
template <typename Request, typename Response, typename Call>
grpc::Status ServeStream(Metrics* metrics, std::string_view service, std::string_view rpc,
                         grpc::ServerContext* context,
                         grpc::ServerReaderWriter<Response, Request>* stream, Call&& call) {
  Request request;
  Response response;
  const std::unique_ptr<StreamWatchdog::Registration> watch =
      StreamWatchdog::Global().Watch(context);
  while (stream->Read(&request)) {
    watch->Touch();
    response.Clear();
    const grpc::Status s =
        ForwardRpc(metrics, service, rpc, [&] { return call(request, &response); });
    if (!s.ok()) return s;
    if (!stream->Write(response)) {
      return grpc::Status(grpc::StatusCode::CANCELLED,
                          std::string(rpc) + ": the client closed the stream");
    }
    watch->Touch();
  }
  if (context->IsCancelled()) {
    return grpc::Status(grpc::StatusCode::CANCELLED,
                        absl::StrCat(std::string(rpc), ": stream cancelled (peer gone, or idle for more than ",
                                     StreamWatchdog::Global().idle_timeout().count(), " ms)"));
  }
  return grpc::Status::OK;
}

}  // namespace scfl::services

#endif  // SCFL_SERVICES_COMMON_GRPC_ADAPTER_H_
