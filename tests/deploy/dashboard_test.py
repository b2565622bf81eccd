#!/usr/bin/env python3
"""Every panel query of deploy/grafana/dashboards/scfl.json, and every example query of
docs/metrics.md, returns data from a live run.

usage: dashboard_test.py SOURCE_DIR BIN_DIR STUBS_DIR

Starts the compose topology as local processes (compose_local.py, the file's own commands, a
shorter chain), Debian's prometheus scraping them with deploy/prometheus.yml's jobs on loopback
(0.5 s scrapes), makes one failing RPC (a malformed EvaluateDeployment, so the errors panel has a
series), runs the driver to completion, then evaluates every target of every panel through
Prometheus's HTTP API (query_range over the run, Grafana's variables set to "All") and fails on an
error or on a query with no finite value. It also checks that every episode of the run reached
Prometheus (the episode counters and the driver's final-scrape wait). Skipped, with a message,
where prometheus, python3-yaml or python3-grpcio is missing.
"""
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import unittest
import urllib.parse
import urllib.request

SOURCE, BIN, STUBS = sys.argv[1:4]
del sys.argv[1:4]
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(SOURCE, "clients", "python"))
os.environ["SCFL_PYTHON_STUBS"] = STUBS

PROMETHEUS = shutil.which("prometheus") or "/usr/bin/prometheus"
missing = [what for what, ok in (("prometheus", os.access(PROMETHEUS, os.X_OK)),) if not ok]
try:
    import yaml
except ImportError:
    missing.append("python3-yaml")
try:
    import scfl_client
except ImportError:
    missing.append("python3-grpcio / the Python stubs")
if missing:
    print(f"SKIP: {', '.join(missing)} not installed (scripts/install-deps.sh installs them)")
    sys.exit(77)  # ctest: skipped (SKIP_RETURN_CODE)

from compose_local import Topology, short  # noqa: E402
from procs import free_port, wait_for  # noqa: E402

DASHBOARD = os.path.join(SOURCE, "deploy", "grafana", "dashboards", "scfl.json")
SCRAPE = "500ms"
RATE_INTERVAL = "2s"  # Grafana's $__rate_interval for these scrapes (4 x the scrape interval)
EPISODES_PER_PHASE = 6  # a run of several seconds: every series gets several scrapes (4 was
# too short once the distributed mode got faster: a phase could fall between two scrapes)


def panel_queries(dashboard):
    """(panel title, refId, expr) of every target of every panel, rows' panels included."""
    out = []

    def walk(panels):
        for p in panels:
            walk(p.get("panels", []))
            for t in p.get("targets", []):
                out.append((p["title"], t["refId"], t["expr"]))
    walk(dashboard["panels"])
    return out


def doc_queries(path):
    """(section, line number, expr) of every query line of the ```promql blocks of a doc."""
    out, inside = [], False
    with open(path) as f:
        for n, line in enumerate(f, 1):
            if line.startswith("```"):
                inside = line.strip() == "```promql"
                continue
            line = line.strip()
            if inside and line and not line.startswith("#"):
                out.append((os.path.basename(path), n, line))
    return out


def substitute(expr, variables):
    expr = expr.replace("$__rate_interval", RATE_INTERVAL)
    for name in variables:
        expr = expr.replace(f"${name}", ".*")  # "All"
    assert "$" not in expr, expr
    return expr


class Prometheus:
    def __init__(self, config, tmp):
        self.port = free_port()
        path = os.path.join(tmp, "prometheus.yml")
        with open(path, "w") as f:
            yaml.safe_dump(config, f)
        self.log = open(os.path.join(tmp, "prometheus.log"), "w")
        self.proc = subprocess.Popen(
            [PROMETHEUS, f"--config.file={path}", f"--storage.tsdb.path={tmp}/tsdb",
             f"--web.listen-address=127.0.0.1:{self.port}", "--log.level=warn"],
            stdout=self.log, stderr=subprocess.STDOUT)
        if not wait_for(self._ready, 30):
            raise RuntimeError("prometheus did not become ready; see " + self.log.name)

    def _ready(self):
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/-/ready", timeout=1) as r:
                return r.status == 200
        except OSError:
            return False

    def api(self, path, **params):
        url = f"http://127.0.0.1:{self.port}/api/v1/{path}?" + urllib.parse.urlencode(params)
        try:
            with urllib.request.urlopen(url, timeout=30) as r:
                return json.load(r)
        except urllib.error.HTTPError as e:
            return json.load(e)

    def stop(self):
        self.proc.terminate()
        self.proc.wait(30)
        self.log.close()


class DashboardTest(unittest.TestCase):
    def test_every_panel_query_returns_data_from_a_live_run(self):
        with open(DASHBOARD) as f:
            dashboard = json.load(f)
        variables = [v["name"] for v in dashboard["templating"]["list"]]
        queries = panel_queries(dashboard)
        self.assertGreaterEqual(len(queries), 20)
        tmp = tempfile.mkdtemp(prefix="scfl_dashboard_")
        topo = Topology(SOURCE, BIN, tmp, short(EPISODES_PER_PHASE))
        prometheus = None
        try:
            topo.start_services()
            topo.driver_argv()  # chooses the driver's metrics port for the scrape config
            prometheus = Prometheus(topo.prometheus_config(SCRAPE), tmp)

            def services_scraped():
                r = prometheus.api("query", query="sum(up)")
                return bool(r["data"]["result"]) and float(r["data"]["result"][0]["value"][1]) >= 6
            self.assertTrue(wait_for(services_scraped, 30), "prometheus never scraped the services")
            start = time.time()
            # One failing call, so that the errors panel has a series.
            # (Over mutual TLS with the driver's credentials, as every compose link.)
            address = topo.ports["env"][0]
            driver_certs = os.path.join(topo.certs, "driver")
            with open(os.path.join(driver_certs, "token")) as f:
                token = f.read().strip()
            channel = scfl_client.tls_channel(
                address, ca=os.path.join(driver_certs, "ca.pem"),
                cert=os.path.join(driver_certs, "cert.pem"),
                key=os.path.join(driver_certs, "key.pem"), token=token)
            with scfl_client.EnvClient(address, channel=channel) as env:
                with self.assertRaises(scfl_client.ServiceError):
                    env.evaluate_deployment("{\"environment\": \"urban\"")
            argv = topo.start_driver()
            code = topo.driver.wait(timeout=600)
            with open(os.path.join(tmp, "driver.stderr")) as f:
                self.assertEqual(code, 0, f"{argv}\n{f.read()}")
            time.sleep(2)  # the services' last samples
            end = time.time()
            up = prometheus.api("query", query="max_over_time(up[1m])", time=end)
            self.assertEqual(sorted(float(u["value"][1]) for u in up["data"]["result"]), [1.0] * 7,
                             up)

            failures = []
            for title, ref, expr in queries:
                q = substitute(expr, variables)
                r = prometheus.api("query_range", query=q, start=start - 5, end=end, step="0.5")
                if r.get("status") != "success":
                    failures.append(f"{title} [{ref}]: {r.get('error')}: {q}")
                    continue
                finite = [v for s in r["data"]["result"] for _, v in s["values"]
                          if math.isfinite(float(v))]
                if not finite:
                    failures.append(f"{title} [{ref}]: no data: {q}")
            # And every example query of docs/metrics.md.
            docs = doc_queries(os.path.join(SOURCE, "docs", "metrics.md"))
            self.assertGreaterEqual(len(docs), 20)
            for doc, line, q in docs:
                r = prometheus.api("query_range", query=q, start=start - 5, end=end, step="0.5")
                if r.get("status") != "success":
                    failures.append(f"{doc}:{line}: {r.get('error')}: {q}")
                elif not any(math.isfinite(float(v)) for s in r["data"]["result"]
                             for _, v in s["values"]):
                    failures.append(f"{doc}:{line}: no data: {q}")
            self.assertEqual(failures, [], "\n".join(failures))

            # No episode was lost to the scrape interval: the counters reached Prometheus whole.
            r = prometheus.api("query", query="sum(max_over_time(scfl_episodes_total[10m]))",
                               time=end)
            self.assertEqual(float(r["data"]["result"][0]["value"][1]), 3.0 * EPISODES_PER_PHASE, r)
            r = prometheus.api("query", query="sum(max_over_time(scfl_episode_reward_count[10m]))",
                               time=end)
            self.assertEqual(float(r["data"]["result"][0]["value"][1]), 3.0 * EPISODES_PER_PHASE, r)
            print(f"{len(queries)} panel queries and {len(docs)} docs/metrics.md queries returned "
                  f"data", file=sys.stderr)
        finally:
            if prometheus:
                prometheus.stop()
            topo.stop()


if __name__ == "__main__":
    unittest.main(verbosity=2)
