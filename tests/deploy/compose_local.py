"""deploy/docker-compose.yml's topology as local processes, from the file's own commands.

Every service whose command is an SCFL binary is started on loopback from its compose `command`
(the binary from the build tree; `0.0.0.0:50051` and `--metrics-port 9100` become free loopback
ports; a peer's `NAME:50051` becomes NAME's address; `/runs` a temporary folder; relative paths
resolve against the source tree, which the image copies to its WORKDIR; `/certs` the folder of a
scripts/dev-certs.sh output that the service's compose volume mounts there, its own), its compose
healthcheck is
run the same way until it passes, and `depends_on: condition: service_healthy` is honoured before
the driver starts. deploy/prometheus.yml becomes a loopback config with the same jobs and labels.
So the compose file and what the tests run cannot drift apart.
"""
import copy
import os
import subprocess
import time

import yaml  # python3-yaml (scripts/install-deps.sh)

from procs import Service, free_port

# The compose command trains configs/quick.yaml (75 episodes of 200 steps); the tests run the same
# command with a shorter chain, so that they take seconds.
def short(episodes_per_phase=2):
    return ["--set", f"chain.0.episodes={episodes_per_phase}",
            "--set", f"chain.1.episodes={episodes_per_phase}",
            "--set", f"chain.2.episodes={episodes_per_phase}",
            "--set", "env.horizon=40", "--set", "evaluation.episodes=1"]


SHORT = short()
SCFL_BINARIES = ("scfl", "scfl-env", "scfl-learner", "scfl-federation")
GRPC_PORT, METRICS_PORT = "50051", "9100"


def load(source):
    with open(os.path.join(source, "deploy", "docker-compose.yml")) as f:
        return yaml.safe_load(f)


class Topology:
    def __init__(self, source, bin_dir, tmp, driver_extra_args=()):
        self.source, self.bin, self.tmp = source, bin_dir, tmp
        self.compose = load(source)
        self.services = self.compose["services"]
        self.driver_extra_args = list(driver_extra_args)
        self.procs = {}      # name -> Service
        self.ports = {}      # name -> (grpc address, metrics port)
        self.driver = None   # the driver's Popen
        self.driver_metrics_port = None
        self.runs = os.path.join(tmp, "runs")
        os.makedirs(self.runs, exist_ok=True)
        # The credentials the compose file mounts at /certs, made as deploy/README.md says.
        self.certs = os.path.join(tmp, "certs")
        subprocess.run([os.path.join(source, "scripts", "dev-certs.sh"), self.certs],
                       check=True, capture_output=True)

    # The compose names of the SCFL services and the driver, in file order.
    def scfl_services(self):
        return [n for n, s in self.services.items()
                if s.get("command") and s["command"][0] in SCFL_BINARIES[1:]]

    def driver_name(self):
        return next(n for n, s in self.services.items()
                    if s.get("command") and s["command"][0] == "scfl")

    def certs_of(self, name):
        """The local folder the compose file mounts at /certs in service `name`'s container."""
        for volume in self.services[name].get("volumes", []):
            source, target = volume.split(":")[:2]
            if target == "/certs":
                assert source.startswith("./certs"), volume
                return os.path.join(self.certs, source[len("./certs"):].lstrip("/"))
        return None

    def _map(self, argv, own=None, metrics_port=None, certs=None):
        certs = certs or (self.certs_of(own) if own else None)
        out = []
        for i, a in enumerate(argv):
            if i == 0 and a in SCFL_BINARIES:
                a = os.path.join(self.bin, a)
            elif a == f"0.0.0.0:{GRPC_PORT}" and own:
                a = self.ports[own][0]
            elif a.endswith(f":{GRPC_PORT}") and a.split(":")[0] in self.ports:
                a = self.ports[a.split(":")[0]][0]
            elif a == f"127.0.0.1:{GRPC_PORT}" and own:  # a healthcheck of its own container
                a = self.ports[own][0]
            elif a == METRICS_PORT and argv[i - 1] == "--metrics-port":
                a = str(metrics_port)
            elif a == "0.0.0.0" and argv[i - 1] == "--metrics-host":
                a = "127.0.0.1"
            elif a.startswith("/runs/"):
                a = os.path.join(self.runs, a[len("/runs/"):])
            elif a.startswith("/certs/"):
                assert certs, f"{argv[0]} names {a} but mounts no /certs"
                a = os.path.join(certs, a[len("/certs/"):])
            out.append(a)
        return out

    def healthcheck(self, name):
        """The service's compose healthcheck, run locally; True when it passes."""
        test = self.services[name]["healthcheck"]["test"]
        assert test[0] == "CMD", test
        r = subprocess.run(self._map(test[1:], own=name), capture_output=True, text=True,
                           timeout=30)
        return r.returncode == 0

    def start_services(self):
        for name in self.scfl_services():
            self.ports[name] = (f"127.0.0.1:{free_port()}", free_port())
        for name in self.scfl_services():
            argv = self._map(self.services[name]["command"], own=name,
                             metrics_port=self.ports[name][1])
            self.procs[name] = Service(argv, name, self.tmp)
            assert self.procs[name].address == self.ports[name][0], (name, argv)
        for name in self.scfl_services():
            h = self.services[name]["healthcheck"]
            deadline = time.time() + 30
            while not self.healthcheck(name):
                if time.time() > deadline:
                    raise RuntimeError(f"{name}: healthcheck {h['test']} never passed")
                time.sleep(0.2)

    def driver_argv(self):
        name = self.driver_name()
        d = self.services[name]
        for dep, cond in d.get("depends_on", {}).items():
            if dep in self.procs:
                assert cond["condition"] == "service_healthy", (dep, cond)
                assert self.healthcheck(dep), dep
        if self.driver_metrics_port is None:
            self.driver_metrics_port = free_port()
        return self._map(d["command"], metrics_port=self.driver_metrics_port,
                         certs=self.certs_of(name)) + self.driver_extra_args

    def start_driver(self):
        argv = self.driver_argv()
        self.driver_out = open(os.path.join(self.tmp, "driver.stdout"), "w")
        self.driver_err = open(os.path.join(self.tmp, "driver.stderr"), "w")
        self.driver = subprocess.Popen(argv, cwd=self.source, stdout=self.driver_out,
                                       stderr=self.driver_err)
        return argv

    def run_folder(self):
        argv = self.services[self.driver_name()]["command"]
        return self._map([argv[argv.index("--out") + 1]])[0]

    def prometheus_config(self, scrape_interval="1s"):
        with open(os.path.join(self.source, "deploy", "prometheus.yml")) as f:
            config = yaml.safe_load(f)
        config = copy.deepcopy(config)
        config["global"]["scrape_interval"] = scrape_interval
        config["global"]["evaluation_interval"] = scrape_interval
        driver = self.driver_name()
        for job in config["scrape_configs"]:
            for sc in job["static_configs"]:
                targets = []
                for t in sc["targets"]:
                    host, port = t.split(":")
                    assert port == METRICS_PORT, t
                    p = self.driver_metrics_port if host == driver else self.ports[host][1]
                    targets.append(f"127.0.0.1:{p}")
                sc["targets"] = targets
        return config

    def stop(self):
        codes = {}
        if self.driver is not None and self.driver.poll() is None:
            self.driver.kill()
            self.driver.wait()
        for name, p in self.procs.items():
            codes[name] = p.stop()
        return codes
