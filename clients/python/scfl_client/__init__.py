"""Python client of the SCFL platform's gRPC services (protos/scfl/v1).

    from scfl_client import EnvClient, ScflParallelEnv
    with EnvClient("127.0.0.1:50051") as env:
        print(env.evaluate_deployment({"environment": "urban", "uavs": [[600, 1000, 100]],
                                       "users": [[600, 1000]]}))

Needs Debian's python3-grpcio and python3-protobuf, and the stubs CMake generates into
build/python (see scfl_client/_stubs.py).
"""
from ._stubs import ensure_stubs

ensure_stubs()

from .client import (  # noqa: E402
    EnvClient,
    FederationClient,
    LearnerClient,
    ServiceError,
    check_health,
    tls_channel,
)
from .parallel_env import ScflParallelEnv  # noqa: E402

__all__ = [
    "EnvClient",
    "FederationClient",
    "LearnerClient",
    "ScflParallelEnv",
    "ServiceError",
    "check_health",
    "tls_channel",
]
