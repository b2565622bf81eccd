#!/usr/bin/env python3
"""Server reflection is served only with --reflection (issue 24 item 5).

usage: reflection_test.py SOURCE_DIR BIN_DIR STUBS_DIR

A raw ServerReflectionInfo call (v1alpha, list_services) against scfl-env, scfl-federation and
scfl-learner started without --reflection must end UNIMPLEMENTED; with --reflection it is answered.
"""
import os
import sys
import tempfile
import unittest

SOURCE, BIN, STUBS = sys.argv[1:4]
del sys.argv[1:4]
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
os.environ["SCFL_PYTHON_STUBS"] = STUBS

import grpc  # noqa: E402

from procs import Service  # noqa: E402

METHOD = "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo"
LIST_SERVICES = b"\x3a\x00"  # ServerReflectionRequest{list_services: ""}: field 7, empty string


def reflect(address):
    """The first response's bytes, or the grpc.StatusCode of the failed call."""
    with grpc.insecure_channel(address) as channel:
        call = channel.stream_stream(METHOD, request_serializer=None,
                                     response_deserializer=None)
        try:
            for response in call(iter([LIST_SERVICES]), timeout=10):
                return response
            return b""
        except grpc.RpcError as e:
            return e.code()


class ReflectionTest(unittest.TestCase):
    def run_service(self, name, extra):
        tmp = tempfile.mkdtemp(prefix="scfl_reflection_")
        svc = Service([os.path.join(BIN, "scfl-" + name), "--listen", "127.0.0.1:0",
                       "--insecure"] + extra, name, tmp)
        try:
            return reflect(svc.address)
        finally:
            self.assertEqual(svc.stop(), 0)

    def test_off_by_default_on_every_service(self):
        for name in ("env", "federation", "learner"):
            with self.subTest(name):
                self.assertEqual(self.run_service(name, []), grpc.StatusCode.UNIMPLEMENTED)

    def test_on_with_the_flag(self):
        got = self.run_service("env", ["--reflection"])
        self.assertIsInstance(got, bytes)
        self.assertIn(b"scfl.v1.EnvService", got)


if __name__ == "__main__":
    unittest.main()
