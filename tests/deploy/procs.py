"""Helpers of the deploy tests: start the service binaries on loopback, free ports, wait."""
import os
import re
import signal
import socket
import subprocess
import time

START_LINE = re.compile(r"listening on (\S+) metrics on (-?\d+)")


_given = set()


def free_port() -> int:
    """A loopback port free now and never given before by this process (two services started
    one after the other must not get the same one)."""
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in _given:
            _given.add(port)
            return port


class Service:
    """A service binary started with --listen 127.0.0.1:0; reads its start line for the ports."""

    def __init__(self, argv, name, log_dir, env=None):
        self.name = name
        self.argv = argv
        self.log = open(os.path.join(log_dir, f"{name}.stderr"), "w")
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self.log, text=True,
                                     env=env)
        line = self.proc.stdout.readline()
        m = START_LINE.search(line)
        if not m:
            self.stop()
            raise RuntimeError(f"{name}: no start line (got {line!r}); argv {argv}")
        self.address = m.group(1)
        self.metrics_port = int(m.group(2))

    def stop(self, timeout=10):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()
        return self.proc.returncode


def wait_for(predicate, timeout, step=0.1):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return False
