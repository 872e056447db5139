"""The Kubernetes manifests are well-formed and point at routes the service really serves."""

from pathlib import Path

import pytest
import yaml

from service.app import create_app
from service.settings import Settings

K8S = Path(__file__).resolve().parents[2] / "deploy" / "k8s"
API_VERSIONS = {
    "Deployment": "apps/v1",
    "Service": "v1",
    "HorizontalPodAutoscaler": "autoscaling/v2",
    "PodDisruptionBudget": "policy/v1",
}


def load() -> dict[str, dict]:
    docs = {}
    for path in sorted(K8S.glob("*.yaml")):
        if path.name == "kustomization.yaml":
            continue
        for doc in yaml.safe_load_all(path.read_text()):
            docs[doc["kind"]] = doc
    return docs


@pytest.fixture(scope="module")
def docs() -> dict[str, dict]:
    return load()


@pytest.fixture(scope="module")
def container(docs) -> dict:
    (c,) = docs["Deployment"]["spec"]["template"]["spec"]["containers"]
    return c


def test_every_kind_is_present_with_its_api_version(docs):
    assert {k: d["apiVersion"] for k, d in docs.items()} == API_VERSIONS
    for d in docs.values():
        assert d["metadata"]["name"] == "grasp-service"


def test_kustomization_lists_every_manifest():
    listed = set(yaml.safe_load((K8S / "kustomization.yaml").read_text())["resources"])
    assert listed == {p.name for p in K8S.glob("*.yaml")} - {"kustomization.yaml"}


def test_selectors_match_pod_labels(docs):
    labels = docs["Deployment"]["spec"]["template"]["metadata"]["labels"]
    assert docs["Deployment"]["spec"]["selector"]["matchLabels"].items() <= labels.items()
    assert docs["Service"]["spec"]["selector"].items() <= labels.items()
    assert docs["PodDisruptionBudget"]["spec"]["selector"]["matchLabels"].items() <= labels.items()
    assert docs["HorizontalPodAutoscaler"]["spec"]["scaleTargetRef"]["name"] == docs["Deployment"]["metadata"]["name"]


def test_at_least_two_replicas_and_a_disruption_budget(docs):
    assert docs["Deployment"]["spec"]["replicas"] >= 2
    assert docs["HorizontalPodAutoscaler"]["spec"]["minReplicas"] >= 2
    assert docs["PodDisruptionBudget"]["spec"]["minAvailable"] >= 1


def test_cpu_requests_equal_limits_equal_ort_threads(container):
    env = {e["name"]: e["value"] for e in container["env"]}
    res = container["resources"]
    assert res["requests"]["cpu"] == res["limits"]["cpu"] == env["GRASP_INTRA_OP_THREADS"]
    assert res["requests"]["memory"] == res["limits"]["memory"]
    # every env var the pod sets is a real setting of the service
    fields = {f"GRASP_{name.upper()}" for name in Settings.model_fields}
    assert set(env) <= fields


def test_probes_point_at_real_routes(container):
    app = create_app(Settings(model_dir=Path("/nonexistent")))
    routes = set(app.openapi()["paths"])
    assert container["livenessProbe"]["httpGet"]["path"] == "/healthz"
    assert container["readinessProbe"]["httpGet"]["path"] == "/readyz"
    assert container["startupProbe"]["httpGet"]["path"] == "/readyz"
    for probe in ("livenessProbe", "readinessProbe", "startupProbe"):
        assert container[probe]["httpGet"]["path"] in routes
        assert container[probe]["httpGet"]["port"] == container["ports"][0]["name"]
    assert "preStop" in container["lifecycle"]


def test_runs_as_non_root_with_read_only_root(docs, container):
    pod = docs["Deployment"]["spec"]["template"]["spec"]
    assert pod["securityContext"]["runAsNonRoot"] is True and pod["securityContext"]["runAsUser"] != 0
    sc = container["securityContext"]
    assert sc["readOnlyRootFilesystem"] is True and sc["allowPrivilegeEscalation"] is False
    assert sc["capabilities"]["drop"] == ["ALL"]
