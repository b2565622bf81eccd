"""Finds the generated gRPC stubs (scfl.v1.*_pb2, grpc_health.v1.health_pb2).

CMake generates them at build time into build/python (target scfl_python_stubs). They are found,
in order, on sys.path as it is, in $SCFL_PYTHON_STUBS, or in build/python of this repository.
"""
import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
_REPO_BUILD = os.path.normpath(os.path.join(_HERE, "..", "..", "..", "build", "python"))


def _importable() -> bool:
    try:
        import scfl.v1.env_pb2  # noqa: F401
        return True
    except ImportError:
        return False


def ensure_stubs() -> None:
    if _importable():
        return
    for path in (os.environ.get("SCFL_PYTHON_STUBS"), _REPO_BUILD):
        if path and os.path.isdir(os.path.join(path, "scfl", "v1")):
            sys.path.insert(0, path)
            if _importable():
                return
            sys.path.remove(path)
    raise ImportError(
        "scfl_client: the generated stubs (scfl/v1/*_pb2.py) are not found: build them with "
        "`cmake --build build --target scfl_python_stubs` and/or set SCFL_PYTHON_STUBS=build/python")
