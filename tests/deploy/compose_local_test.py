#!/usr/bin/env python3
"""deploy/: the compose file is valid (docker-compose config, where it exists) and made real
(healthchecks, service_healthy, pinned images, a non-root image with a HEALTHCHECK, a
.dockerignore), and its topology runs to completion as local processes from its own commands.

usage: compose_local_test.py SOURCE_DIR BIN_DIR
"""
import csv
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import unittest

SOURCE, BIN = sys.argv[1:3]
del sys.argv[1:3]
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

try:
    import yaml  # noqa: F401
except ImportError:
    print("SKIP: python3-yaml is not installed (scripts/install-deps.sh installs it)")
    sys.exit(77)  # ctest: skipped (SKIP_RETURN_CODE)

from compose_local import SHORT, Topology, load  # noqa: E402

class ComposeFileTest(unittest.TestCase):
    def setUp(self):
        self.compose = load(SOURCE)
        self.services = self.compose["services"]

    def test_docker_compose_config_accepts_it(self):
        for cmd in (["docker-compose"], ["docker", "compose"]):
            if shutil.which(cmd[0]) is None:
                continue
            probe = subprocess.run(cmd + ["version"], capture_output=True, text=True)
            if probe.returncode != 0:
                continue
            r = subprocess.run(cmd + ["-f", os.path.join(SOURCE, "deploy", "docker-compose.yml"),
                                      "config", "-q"], capture_output=True, text=True, timeout=60)
            self.assertEqual(r.returncode, 0, r.stderr)
            return
        self.skipTest("neither docker-compose nor docker compose is installed")

    def test_the_stack_is_made_real(self):
        driver = next(n for n, s in self.services.items() if s.get("command", [""])[0] == "scfl")
        grpc_services = [n for n, s in self.services.items()
                         if s.get("command", [""])[0] in ("scfl-env", "scfl-federation",
                                                          "scfl-learner")]
        self.assertEqual(len(grpc_services), 6)
        names = {"scfl-env": "scfl.v1.EnvService", "scfl-federation": "scfl.v1.FederationService",
                 "scfl-learner": "scfl.v1.LearnerService"}
        for n in grpc_services + [driver]:
            # Mutual TLS by default (docs/reliability.md): certificates, and tokens for callers.
            command = self.services[n]["command"]
            self.assertNotIn("--insecure", command, n)
            for flag in ("--tls-cert", "--tls-key", "--tls-ca"):
                self.assertIn(flag, command, n)
            self.assertIn("--tokens" if n != driver else "--token-file", command, n)
        for n in grpc_services:
            test = self.services[n]["healthcheck"]["test"]
            self.assertIn("--tls-cert", test, n)
            self.assertEqual(test[:3], ["CMD", "scfl", "health"], n)
            self.assertIn(names[self.services[n]["command"][0]], test, n)
            self.assertEqual(self.services[driver]["depends_on"][n],
                             {"condition": "service_healthy"}, n)
        for n, s in self.services.items():
            image = s.get("image", "")
            self.assertRegex(image, r":[\w.-]+$", f"{n}: pin the image tag")
            self.assertNotIn(":latest", image, n)
        self.assertEqual(self.services[driver]["restart"], "no")
        self.assertIn("--final-scrape-wait", self.services[driver]["command"])
        self.assertEqual(self.services["grafana"]["depends_on"]["prometheus"],
                         {"condition": "service_healthy"})
        for volume in self.services["grafana"]["volumes"]:
            host = volume.split(":")[0]
            self.assertTrue(os.path.isdir(os.path.join(SOURCE, "deploy", host)), volume)
        with open(os.path.join(SOURCE, "deploy", "Dockerfile")) as f:
            dockerfile = f.read()
        self.assertRegex(dockerfile, r"\nUSER (?!root)\w+")
        self.assertIn("\nHEALTHCHECK ", dockerfile)
        self.assertIn("make build", dockerfile)  # the same build steps as CI
        for line in re.findall(r"^FROM (\S+)", dockerfile, re.M):
            self.assertRegex(line, r":\d+\.\d+", f"pin the base image: {line}")
        with open(os.path.join(SOURCE, ".dockerignore")) as f:
            ignored = f.read().split()
        for entry in (".git", "build", "runs"):
            self.assertIn(entry, ignored)


    def test_each_container_is_given_only_its_own_credential(self):
        """Issue 24: compose mounted the whole certs folder (CA key, driver token) everywhere.
        Each container now mounts its own dev-certs.sh folder; read what each one is given."""
        tmp = tempfile.mkdtemp(prefix="scfl_compose_certs_")
        try:
            certs = os.path.join(tmp, "certs")
            subprocess.run([os.path.join(SOURCE, "scripts", "dev-certs.sh"), certs],
                           check=True, capture_output=True)
            with open(os.path.join(certs, "ca", "ca.key")) as f:
                ca_key = f.read()
            tokens = {}
            for name in os.listdir(certs):
                path = os.path.join(certs, name, "token")
                if os.path.exists(path):
                    with open(path) as f:
                        tokens[name] = f.read().strip()
            self.assertEqual(sorted(tokens), ["driver", "learner-0", "learner-1", "learner-2",
                                              "learner-3"])
            scfl = [n for n, s in self.services.items()
                    if s.get("command", [""])[0].startswith("scfl")]
            self.assertEqual(len(scfl), 7)
            for n in scfl:
                mounts = [v for v in self.services[n].get("volumes", [])
                          if v.split(":")[0].startswith("./certs")]
                self.assertEqual(mounts, [f"./certs/{n}:/certs:ro"], n)
                given = ""
                folder = os.path.join(certs, n)
                files = sorted(os.listdir(folder))
                for f in files:
                    self.assertEqual(os.stat(os.path.join(folder, f)).st_mode & 0o077, 0, (n, f))
                    with open(os.path.join(folder, f)) as fh:
                        given += fh.read()
                # Every /certs path of its command and healthcheck is one of its own files.
                argv = self.services[n]["command"] + self.services[n].get(
                    "healthcheck", {}).get("test", [])
                for a in argv:
                    if a.startswith("/certs/"):
                        self.assertIn(a[len("/certs/"):], files, (n, a))
                self.assertNotIn(ca_key.strip(), given, n)
                self.assertNotIn("ca.key", files, n)
                for other, token in tokens.items():
                    if other == n:
                        self.assertIn(token, given)
                    else:
                        self.assertNotIn(token, given, f"{n} is given {other}'s token")
                if "tokens" in files:
                    with open(os.path.join(folder, "tokens")) as fh:
                        for line in fh:
                            if line.strip() and not line.startswith("#"):
                                self.assertRegex(line.strip(), r"^\S+ sha256:[0-9a-f]{64}$", n)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


class ComposeTopologyTest(unittest.TestCase):
    def test_the_topology_runs_to_completion_as_local_processes(self):
        tmp = tempfile.mkdtemp(prefix="scfl_compose_")
        topo = Topology(SOURCE, BIN, tmp, SHORT)
        try:
            start = time.time()
            topo.start_services()
            argv = topo.start_driver()
            code = topo.driver.wait(timeout=600)
            seconds = time.time() - start
            with open(os.path.join(tmp, "driver.stderr")) as f:
                err = f.read()
            with open(os.path.join(tmp, "driver.stdout")) as f:
                out = f.read()
            self.assertEqual(code, 0, f"{argv}\n{err}")
            self.assertIn("remote mode", out)
            self.assertIn("per phase", out)
            folder = topo.run_folder()
            with open(os.path.join(folder, "episodes.csv")) as f:
                rows = list(csv.DictReader(f))
            self.assertEqual([r["phase"] for r in rows],
                             ["urban", "urban", "suburban", "suburban", "rural", "rural"])
            with open(os.path.join(folder, "evaluations.csv")) as f:
                self.assertGreater(len(list(csv.DictReader(f))), 0)
            with open(os.path.join(folder, "run.json")) as f:
                run = json.load(f)
            self.assertEqual(run["method"], "scfl")
            version = subprocess.run([os.path.join(BIN, "scfl"), "--version"],
                                     capture_output=True, text=True).stdout
            self.assertIn(run["commit"][:12], version)
            for task in ("initial", "urban", "suburban", "rural"):
                self.assertTrue(os.path.isfile(os.path.join(folder, "checkpoints", f"{task}.ckpt")),
                                task)
            print(f"compose topology: {len(rows)} episodes in {seconds:.1f} s", file=sys.stderr)
        finally:
            codes = topo.stop()
        # Every service shuts down cleanly on SIGTERM (what `docker compose down` sends).
        self.assertEqual(set(codes.values()), {0}, codes)


if __name__ == "__main__":
    unittest.main(verbosity=2)
