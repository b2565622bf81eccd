"""Typed clients of EnvService, LearnerService and FederationService (protos/scfl/v1).

Each client owns one channel, puts a deadline on every call (gRPC's own convention: no call
without one), and raises ServiceError naming the service, the address and the RPC when a call
fails. Methods return the proto messages of protos/scfl/v1 (typed by the generated .pyi stubs);
the raw stub is `client.stub` for anything not wrapped here.
"""
from __future__ import annotations

import json
import queue
from typing import Any, Iterable, Iterator, Mapping, Optional, Sequence, Tuple, Union

import grpc

from grpc_health.v1 import health_pb2, health_pb2_grpc
from scfl.v1 import (
    common_pb2,
    env_pb2,
    env_pb2_grpc,
    federation_pb2,
    federation_pb2_grpc,
    learner_pb2,
    learner_pb2_grpc,
)

DEFAULT_TIMEOUT_S = 60.0  # the C++ clients' unary deadline (services/platform/clients.h)


class ServiceError(RuntimeError):
    """A failed call: `code` is the grpc.StatusCode, `details` the server's message."""

    def __init__(self, where: str, rpc: str, error: grpc.RpcError):
        self.code = error.code()
        self.details = error.details()
        super().__init__(f"{where}: {rpc}: {self.code.name}: {self.details}")


def tls_channel(address: str, ca: str, cert: str, key: str, token: Optional[str] = None,
                options: Sequence[Tuple[str, Any]] = ()) -> grpc.Channel:
    """A mutual-TLS channel to a service started with --tls-cert/--tls-key/--tls-ca (PEM file
    paths: the CA the service chains to, this client's certificate and key) that sends `token`
    (the caller's bearer token, e.g. scripts/dev-certs.sh's driver.token) on every call. Pass it
    as `channel=` to EnvClient & co."""
    def read(path: str) -> bytes:
        with open(path, "rb") as f:
            return f.read()
    creds = grpc.ssl_channel_credentials(root_certificates=read(ca), private_key=read(key),
                                         certificate_chain=read(cert))
    if token:
        creds = grpc.composite_channel_credentials(creds, grpc.access_token_call_credentials(token))
    return grpc.secure_channel(address, creds, options=list(options))


def check_health(address: str, service: str = "", timeout: float = 5.0) -> str:
    """grpc.health.v1.Health/Check: the status name ("SERVING", ...); raises ServiceError."""
    with grpc.insecure_channel(address) as channel:
        stub = health_pb2_grpc.HealthStub(channel)
        try:
            response = stub.Check(health_pb2.HealthCheckRequest(service=service), timeout=timeout,
                                  wait_for_ready=True)
        except grpc.RpcError as e:
            raise ServiceError(f"health at {address}", "Check", e) from None
        return health_pb2.HealthCheckResponse.ServingStatus.Name(response.status)


class _Stream:
    """One bidirectional stream used as request -> response, one message at a time."""

    def __init__(self, method: Any, timeout: float):
        self._requests: "queue.Queue[Any]" = queue.Queue()
        self._responses: Iterator[Any] = method(iter(self._requests.get, None), timeout=timeout)

    def call(self, request: Any) -> Any:
        self._requests.put(request)
        return next(self._responses)

    def close(self) -> None:
        self._requests.put(None)


class _Client:
    SERVICE = ""

    def __init__(self, address: str, timeout: float = DEFAULT_TIMEOUT_S,
                 channel: Optional[grpc.Channel] = None):
        self.address = address
        self.timeout = timeout
        # Unlimited message sizes, like the C++ clients (an actor is ~22k doubles).
        self._channel = channel or grpc.insecure_channel(
            address, options=[("grpc.max_receive_message_length", -1),
                              ("grpc.max_send_message_length", -1)])

    def _call(self, rpc: str, request: Any) -> Any:
        try:
            return getattr(self.stub, rpc)(request, timeout=self.timeout)
        except grpc.RpcError as e:
            raise ServiceError(f"{self.SERVICE} at {self.address}", rpc, e) from None

    def health(self, timeout: float = 5.0) -> str:
        """This service's health status by its full name (e.g. scfl.v1.EnvService)."""
        return check_health(self.address, f"scfl.v1.{self.SERVICE}", timeout)

    def wait_ready(self, timeout: float = 10.0) -> None:
        grpc.channel_ready_future(self._channel).result(timeout=timeout)

    def close(self) -> None:
        self._channel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class EnvClient(_Client):
    """EnvService: the aerial-ground world (users, channels, UAV dynamics, KPIs)."""

    SERVICE = "EnvService"

    def __init__(self, address: str, timeout: float = DEFAULT_TIMEOUT_S,
                 channel: Optional[grpc.Channel] = None):
        super().__init__(address, timeout, channel)
        self.stub = env_pb2_grpc.EnvServiceStub(self._channel)
        self._step: Optional[_Stream] = None

    def configure(self, config_yaml: str) -> env_pb2.ConfigureEnvResponse:
        """(Re)creates the environment from a run config (configs/*.yaml text)."""
        self._close_step()
        return self._call("Configure", env_pb2.ConfigureEnvRequest(
            config=common_pb2.RunConfigText(yaml=config_yaml)))

    def reset(self, episode: int) -> env_pb2.ResetResponse:
        """Starts chain episode `episode` (users drawn from the run seed and the episode)."""
        self._close_step()
        return self._call("Reset", env_pb2.ResetRequest(episode=episode))

    def step(self, t: int, actions: Mapping[int, int]) -> env_pb2.StepResponse:
        """Step t with the action of every UAV {uav_id: action in [0, 7)} (one Step stream per
        episode)."""
        request = env_pb2.StepRequest(t=t, actions=[
            env_pb2.UavAction(uav_id=u, action=a) for u, a in sorted(actions.items())])
        if self._step is None:
            # A stream lives one episode; the C++ driver's deadline for it is 15 min.
            self._step = _Stream(self.stub.Step, timeout=900.0)
        try:
            response = self._step.call(request)
        except grpc.RpcError as e:
            self._step = None
            raise ServiceError(f"{self.SERVICE} at {self.address}", "Step", e) from None
        except StopIteration:
            self._step = None
            raise RuntimeError(f"{self.SERVICE} at {self.address}: Step: stream ended") from None
        if response.done:
            self._close_step()
        return response

    def get_state(self) -> env_pb2.GetStateResponse:
        return self._call("GetState", env_pb2.GetStateRequest())

    def evaluate_deployment(self, scenario: Union[str, Mapping[str, Any]]) -> dict:
        """The SPEC 7 contract (`scfl evaluate`): scenario JSON (text or dict) in, result out."""
        text = scenario if isinstance(scenario, str) else json.dumps(scenario)
        response = self._call("EvaluateDeployment",
                              env_pb2.EvaluateDeploymentRequest(scenario_json=text))
        return json.loads(response.result_json)

    def _close_step(self) -> None:
        if self._step is not None:
            self._step.close()
            self._step = None

    def close(self) -> None:
        self._close_step()
        super().close()


class LearnerClient(_Client):
    """LearnerService: one UAV's agent (its actor copy and transitions)."""

    SERVICE = "LearnerService"

    def __init__(self, address: str, timeout: float = DEFAULT_TIMEOUT_S,
                 channel: Optional[grpc.Channel] = None):
        super().__init__(address, timeout, channel)
        self.stub = learner_pb2_grpc.LearnerServiceStub(self._channel)

    def configure(self, config_yaml: str, uav_id: int,
                  actor_params: Sequence[float]) -> learner_pb2.ConfigureLearnerResponse:
        return self._call("Configure", learner_pb2.ConfigureLearnerRequest(
            config=common_pb2.RunConfigText(yaml=config_yaml), uav_id=uav_id,
            actor_params=actor_params))

    def act(self, observations: Iterable[Sequence[float]],
            greedy: bool = False) -> list:
        """One ActResponse per observation, on one Act stream (no feedback is stored)."""
        requests = [learner_pb2.ActRequest(observation=o, greedy=greedy) for o in observations]
        try:
            return list(self.stub.Act(iter(requests), timeout=self.timeout))
        except grpc.RpcError as e:
            raise ServiceError(f"{self.SERVICE} at {self.address}", "Act", e) from None

    def set_actor(self, actor_params: Sequence[float]) -> None:
        self._call("SetActor", learner_pb2.SetActorRequest(actor_params=actor_params))

    def status(self) -> learner_pb2.LearnerStatus:
        return self._call("GetStatus", learner_pb2.GetLearnerStatusRequest())


class FederationClient(_Client):
    """FederationService: the GBS (critic, aggregation, Stage 2 and 3, anchors)."""

    SERVICE = "FederationService"

    def __init__(self, address: str, timeout: float = DEFAULT_TIMEOUT_S,
                 channel: Optional[grpc.Channel] = None):
        super().__init__(address, timeout, channel)
        self.stub = federation_pb2_grpc.FederationServiceStub(self._channel)

    def configure(self, config_yaml: str) -> federation_pb2.ConfigureFederationResponse:
        return self._call("Configure", federation_pb2.ConfigureFederationRequest(
            config=common_pb2.RunConfigText(yaml=config_yaml)))

    def join(self, uav_id: int) -> federation_pb2.JoinResponse:
        return self._call("Join", federation_pb2.JoinRequest(uav_id=uav_id))

    def checkpoint(self) -> bytes:
        return self._call("Checkpoint", federation_pb2.CheckpointRequest()).state

    def restore(self, state: bytes) -> int:
        return self._call("Restore", federation_pb2.RestoreRequest(state=state)).round

    def status(self) -> federation_pb2.FederationStatus:
        return self._call("GetStatus", federation_pb2.GetFederationStatusRequest())
