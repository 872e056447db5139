"""Security properties of the service, each proved on the code or on a running process.

- the optional API key is compared in constant time and guards everything but the health endpoints;
- nothing in the service can unpickle (no pickle modules, every np.load has allow_pickle=False);
- no request field reaches the filesystem (audited: no file is opened while hostile requests are served);
- the server writes only under the temp dir, so it runs with a read-only root filesystem, as a non-root user;
- every runtime dependency of the `serve` extra is pinned in constraints.txt.
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
import tempfile
import textwrap
from importlib import metadata
from pathlib import Path

import httpx
from packaging.requirements import Requirement

from bench.server import CHECK_ENV, ROOT, ServiceProcess

SERVICE = ROOT / "service"
PICKLING_MODULES = {"pickle", "_pickle", "cPickle", "dill", "cloudpickle", "joblib", "shelve", "marshal", "torch"}


def service_sources() -> dict[Path, ast.Module]:
    return {path: ast.parse(path.read_text(), str(path)) for path in sorted(SERVICE.rglob("*.py"))}


def test_api_key_is_compared_in_constant_time():
    tree = ast.parse((SERVICE / "limits.py").read_text())
    api_key = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "ApiKey")
    calls = {ast.unparse(n.func) for n in ast.walk(api_key) if isinstance(n, ast.Call)}
    assert "hmac.compare_digest" in calls
    compares = [n for n in ast.walk(api_key) if isinstance(n, ast.Compare) and "key" in ast.unparse(n)
                and any(isinstance(op, ast.Eq | ast.NotEq) for op in n.ops)]
    assert not compares, [ast.unparse(n) for n in compares]  # no == on the secret anywhere


def test_api_key_guards_every_route_but_health_and_the_viewer_page(model_dir, kit, scene):
    depth, rgb, K, T = scene
    body = kit.json_body(depth, rgb, K, T)
    key = "k3y-" + "x" * 40
    with (ServiceProcess(model_dir, env={**CHECK_ENV, "GRASP_API_KEY": key}) as server,
          httpx.Client(base_url=server.url) as http):
        refused = {
            "none": http.post("/grasp", json=body),
            "wrong": http.post("/grasp", json=body, headers={"x-api-key": "k3y-" + "y" * 40}),
            "prefix": http.post("/grasp", json=body, headers={"x-api-key": key[:-1]}),
            "longer": http.post("/grasp", json=body, headers={"x-api-key": key + "x"}),
            "empty": http.post("/grasp", json=body, headers={"x-api-key": ""}),
            "bearer wrong": http.post("/grasp", json=body, headers={"authorization": "Bearer nope"}),
            "basic": http.post("/grasp", json=body, headers={"authorization": f"Basic {key}"}),
            "models": http.get("/v1/models"),
        }
        assert {name: r.status_code for name, r in refused.items()} == dict.fromkeys(refused, 401)
        assert all(r.json()["error"]["code"] == "unauthorized" for r in refused.values())
        assert http.post("/grasp", json=body, headers={"x-api-key": key}).status_code == 200
        assert http.post("/grasp", json=body, headers={"authorization": f"Bearer {key}"}).status_code == 200
        assert http.get("/v1/models", headers={"x-api-key": key}).status_code == 200
        for path in ("/healthz", "/readyz", "/metrics", "/v2/health/live", "/v2/health/ready", "/ui"):
            assert http.get(path).status_code == 200, path
        server.terminate(timeout_s=20)
        assert key not in server.log_text()


def test_refusals_on_open_inference_routes_are_answered_and_logged_without_a_crash(model_dir):
    """A 401 on a /v2 route is refused before routing; labelling it for the access log must not raise (which
    drops the connection and loses the metric)."""
    with ServiceProcess(model_dir, env={**CHECK_ENV, "GRASP_API_KEY": "secret"}) as server:
        statuses = [httpx.get(server.url + "/v2/models/tiny_depth").status_code,  # one connection each: a crash
                    httpx.post(server.url + "/v2/models/tiny_depth/infer", json={}).status_code,  # resets it
                    httpx.get(server.url + "/healthz").status_code]
        metrics = httpx.get(server.url + "/metrics").text
        server.terminate(timeout_s=20)
        log = server.log_text()
    assert statuses == [401, 401, 200]
    assert "Exception in ASGI application" not in log and "unhandled error" not in log
    assert 'route="/v2/models/{name}/infer"' in metrics


def test_no_pickle_anywhere_in_the_service():
    problems = []
    for path, tree in service_sources().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                problems += [f"{path.name}: import {n}" for n in names if n.split(".")[0] in PICKLING_MODULES]
            if isinstance(node, ast.Call) and ast.unparse(node.func).endswith(("np.load", "numpy.load")):
                flags = {k.arg: ast.unparse(k.value) for k in node.keywords}
                if flags.get("allow_pickle") != "False":
                    problems.append(f"{path.name}:{node.lineno}: {ast.unparse(node)} without allow_pickle=False")
            if isinstance(node, ast.Call) and ast.unparse(node.func) in ("eval", "exec", "yaml.load"):
                problems.append(f"{path.name}:{node.lineno}: {ast.unparse(node.func)}")
    assert not problems, problems


AUDIT_REQUESTS = r'''
import json, mimetypes, sys
from pathlib import Path
from fastapi.testclient import TestClient
from service.app import create_app
from service.settings import Settings

model_dir, body = Path(sys.argv[1]), json.loads(Path(sys.argv[2]).read_text())
opened = []
recording = False

def hook(event, args):
    if recording and event in ("open", "os.listdir", "os.scandir", "glob.glob", "os.stat"):
        opened.append([event, str(args[0])])

sys.addaudithook(hook)
mimetypes.init()  # the test client reads /etc/mime.types for multipart uploads; that is the client, not the app
with TestClient(create_app(Settings(model_dir=model_dir, warmup_runs=1, intra_op_threads=1))) as client:
    client.post("/grasp", json=body)  # first request: lazy imports happen here, not under audit
    recording = True
    statuses = []
    evil = "../../../../etc/passwd"
    for options in ({"mode": evil}, {"mode": "depth/../../x"}, {"roi": evil}):
        statuses.append(client.post("/grasp", json={**body, "options": options}).status_code)
    statuses.append(client.post("/grasp", json={**body, "depth": {**body["depth"], "encoding": evil}}).status_code)
    replaced_id = client.post("/grasp", json=body, headers={"x-request-id": evil}).headers["x-request-id"]
    statuses.append(client.post("/v2/models/..%2F..%2Fetc%2Fpasswd/infer", json={}).status_code)
    statuses.append(client.get("/v2/models/" + evil).status_code)
    statuses.append(client.post("/grasp", files={"depth": (evil, b"x"), "request": (evil, b"{}")}).status_code)
    recording = False
print(json.dumps({"opened": opened, "statuses": statuses, "request_id": replaced_id}))
'''


def test_no_request_field_reaches_the_filesystem(model_dir, kit, scene, tmp_path):
    """Every path-like field is refused, and an audit hook sees no file touched while they are served."""
    depth, rgb, K, T = scene
    body_path = tmp_path / "body.json"
    body_path.write_text(json.dumps(kit.json_body(depth, rgb, K, T)))
    out = subprocess.run([sys.executable, "-c", AUDIT_REQUESTS, str(model_dir), str(body_path)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert all(400 <= s < 500 for s in result["statuses"]), result["statuses"]
    assert result["opened"] == []
    assert ".." not in result["request_id"]


WRITE_AUDIT = '''
import os, sys
_log = open(os.environ["GRASP_TEST_WRITE_LOG"], "a", buffering=1)
WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC

def _hook(event, args):
    if event == "open":
        path, mode, flags = args
        if isinstance(path, (str, bytes, os.PathLike)) and ((mode and set(mode) & set("wax+")) or flags & WRITE_FLAGS):
            _log.write(f"open\\t{os.fsdecode(path)}\\n")
    elif event in ("os.mkdir", "os.rename", "os.replace", "os.remove", "os.rmdir", "os.chmod", "os.symlink",
                   "os.link", "os.truncate", "shutil.copyfile", "shutil.rmtree"):
        target = args[0]
        _log.write(f"{event}\\t{os.fsdecode(target) if isinstance(target, (str, bytes, os.PathLike)) else target}\\n")

sys.addaudithook(_hook)
'''


def test_server_writes_nothing_outside_the_temp_dir(model_dir, kit, scene, tmp_path):
    """What a read-only root filesystem needs: start, serve, drain and stop writing only under the temp dir."""
    hooks = tmp_path / "hooks"
    hooks.mkdir()
    (hooks / "sitecustomize.py").write_text(textwrap.dedent(WRITE_AUDIT))
    log = tmp_path / "writes.log"
    depth, rgb, K, T = scene
    env = {**CHECK_ENV, "PYTHONPATH": str(hooks), "GRASP_TEST_WRITE_LOG": str(log)}
    with ServiceProcess(model_dir, env=env) as server:
        options = {"return_maps": True, "return_overlay": True, "top_k": 3}
        assert httpx.post(server.url + "/grasp", json=kit.json_body(depth, rgb, K, T, **options),
                          timeout=30).status_code == 200
        assert httpx.get(server.url + "/metrics", timeout=5).status_code == 200
        server.terminate(timeout_s=20)
    writes = [line.split("\t", 1) for line in log.read_text().splitlines()] if log.exists() else []
    temp = Path(tempfile.gettempdir()).resolve()
    outside = [(event, path) for event, path in writes
               if not Path(path).resolve().is_relative_to(temp) and not path.startswith("/dev/")]
    assert not outside, outside


def test_dockerfile_runs_as_non_root_and_compose_has_a_read_only_root():
    lines = [line.strip() for line in (ROOT / "Dockerfile").read_text().splitlines()]
    instructions = [line.split(None, 1) for line in lines if line and not line.startswith("#")]
    users = [i for i, (op, *_) in enumerate(instructions) if op == "USER"]
    assert users, "no USER line: the container would run as root"
    user = instructions[users[-1]][1].split(":")[0]
    assert user not in ("root", "0") and users[-1] > max(i for i, (op, *_) in enumerate(instructions) if op == "RUN")
    compose = (ROOT / "docker-compose.yml").read_text()
    assert re.search(r"^\s*read_only:\s*true", compose, re.M) and "/tmp" in compose


def runtime_closure(extra: str) -> dict[str, Requirement]:
    """Every distribution `pip install .[extra]` pulls in on this platform, from the installed metadata."""
    project = {"extra": extra}
    pyproject = (ROOT / "pyproject.toml").read_text()
    section = re.search(rf"^{extra} = \[(.*?)^\]", pyproject, re.S | re.M).group(1)
    pending = [Requirement(r) for r in re.findall(r'"([^"]+)"', section)]
    pending += [Requirement(r) for r in re.findall(r'"([^"]+)"', re.search(r"^dependencies = \[(.*?)\]",
                                                                            pyproject, re.M).group(1))]
    seen: dict[str, Requirement] = {}
    while pending:
        req = pending.pop()
        name = re.sub(r"[-_.]+", "-", req.name).lower()
        if name in seen or (req.marker is not None and not req.marker.evaluate(project)):
            continue
        seen[name] = req
        for dep in metadata.requires(req.name) or []:
            child = Requirement(dep)
            if child.marker is None or child.marker.evaluate({"extra": ""}):
                pending.append(child)
    return seen


def test_constraints_pin_every_runtime_dependency_of_serve():
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            pins[re.sub(r"[-_.]+", "-", name).lower()] = version
    needed = runtime_closure("serve")
    assert len(needed) >= 10
    unpinned = sorted(name for name in needed if not pins.get(name))
    assert not unpinned, f"runtime dependencies without an == pin in constraints.txt: {unpinned}"
    wrong = {n: (pins[n], metadata.version(n)) for n in needed if pins[n] != metadata.version(n)}
    assert not wrong, f"pins that differ from the tested environment: {wrong}"
