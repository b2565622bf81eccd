// The shared body of the three services' gRPC adapters (services/*/..._grpc.cc): forward a call
// to the service class, record it (Metrics::RecordRpc) and map its status (ToGrpc); and the loop
// of the bidirectional streams (one response per request), served from raw bytes so that a message
// that does not parse is refused (RawStreamService, ServeStream).
#ifndef SCFL_SERVICES_COMMON_GRPC_ADAPTER_H_
#define SCFL_SERVICES_COMMON_GRPC_ADAPTER_H_

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "google/protobuf/descriptor.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/support/method_handler.h"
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

// A bidirectional stream as its handler sees it when served raw: the messages as bytes.
using RawStream = grpc::ServerReaderWriter<grpc::ByteBuffer, grpc::ByteBuffer>;

// A generated service (`Grpc` = pb::EnvService, ...) whose bidirectional streams can be served
// from raw bytes. gRPC's generated stream handler parses each message itself and, when one does
// not parse, makes Read() return false exactly as when the client closes the stream: the handler
// then ends the stream with OK and no response. ServeRawStream("Step", &Adapter::Step) replaces
// that handler by one that hands the handler a RawStream, which ServeStream parses message by
// message (the same parser, so the cost is unchanged), refusing garbage with INVALID_ARGUMENT.
// (Unary requests are parsed by gRPC before any handler runs; StartServer's interceptor gives
// those the same refusal.)
template <typename Grpc>
class RawStreamService : public Grpc::Service {
 protected:
  // Call from the adapter's constructor; `rpc` must be a bidirectional RPC of Grpc (else the
  // process stops here, naming it: a programming error).
  template <typename Adapter>
  void ServeRawStream(std::string_view rpc,
                      grpc::Status (Adapter::*serve)(grpc::ServerContext*, RawStream*)) {
    const google::protobuf::ServiceDescriptor* service =
        google::protobuf::DescriptorPool::generated_pool()->FindServiceByName(
            Grpc::service_full_name());
    const google::protobuf::MethodDescriptor* method =
        service == nullptr ? nullptr : service->FindMethodByName(std::string(rpc));
    if (method == nullptr || !method->client_streaming() || !method->server_streaming()) {
      std::fprintf(stderr, "ServeRawStream: %s/%.*s is not a bidirectional RPC\n",
                   Grpc::service_full_name(), static_cast<int>(rpc.size()), rpc.data());
      std::abort();
    }
    // The generated service adds its methods in the order of the .proto, the descriptor's order.
    this->MarkMethodStreamed(
        method->index(),
        new grpc::internal::BidiStreamingHandler<Adapter, grpc::ByteBuffer, grpc::ByteBuffer>(
            [serve](Adapter* adapter, grpc::ServerContext* context, RawStream* stream) {
              return (adapter->*serve)(context, stream);
            },
            static_cast<Adapter*>(this)));
  }
};

// A bidirectional stream of one response per request: every message read is parsed as a Request
// and answered with call(request, &response) (each recorded as one RPC) until the client closes
// the stream; an error ends the stream with that status, a client gone mid-write with CANCELLED.
// A message that does not parse as a Request ends the stream with INVALID_ARGUMENT
// "scfl.v1.SERVICE/RPC: request is not a valid scfl.v1.TYPE (message N of the stream)" (recorded
// as the RPC's INVALID_ARGUMENT; nothing of it applied, the messages before it answered). The
// stream is watched by StreamWatchdog::Global(): one that neither sends nor receives a message for
// its idle timeout is cancelled (the handler's thread is then free for other callers), and one
// beyond its cap of open streams is refused at once with RESOURCE_EXHAUSTED (not recorded: like
// gRPC's own refusal at the thread cap, it is not the service failing).
template <typename Request, typename Response, typename Call>
grpc::Status ServeStream(Metrics* metrics, std::string_view service, std::string_view rpc,
                         grpc::ServerContext* context, RawStream* stream, Call&& call) {
  grpc::ByteBuffer bytes;
  Request request;
  Response response;
  std::string refused;
  const std::unique_ptr<StreamWatchdog::Registration> watch =
      StreamWatchdog::Global().Watch(context, &refused);
  if (watch == nullptr) {
    return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                        absl::StrCat(std::string(rpc), ": ", refused, "; retry later"));
  }
  for (int64_t n = 1; stream->Read(&bytes); ++n) {
    watch->Touch();
    if (!grpc::SerializationTraits<Request>::Deserialize(&bytes, &request).ok()) {
      if (metrics != nullptr) {
        metrics->RecordRpc(service, rpc, 0.0, absl::StatusCode::kInvalidArgument);
      }
      return UnparseableRequest(
          absl::StrCat(Request::descriptor()->file()->package(), ".", std::string(service), "/",
                       std::string(rpc)),
          Request::descriptor()->full_name(), absl::StrCat("message ", n, " of the stream"));
    }
    response.Clear();
    const grpc::Status s =
        ForwardRpc(metrics, service, rpc, [&] { return call(request, &response); });
    if (!s.ok()) return s;
    bool own_buffer = false;
    if (const grpc::Status serialized =
            grpc::SerializationTraits<Response>::Serialize(response, &bytes, &own_buffer);
        !serialized.ok()) {
      return serialized;
    }
    if (!stream->Write(bytes)) {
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
