"""The distributed-run files in docs/ checked offline: the Kubernetes Indexed Job against the
Kubernetes API's own OpenAPI schemas (kubernetes-validate, which ships them; strict, so an
unknown or misspelled field fails), and its shard arithmetic against the job's completions.
(The Slurm script runs for real under Slurm: scripts/slurm-test.sh.)"""

import copy
import re
from pathlib import Path

import pytest

kv = pytest.importorskip("kubernetes_validate")
yaml = pytest.importorskip("yaml")

MANIFEST = Path(__file__).resolve().parents[2] / "docs" / "k8s-indexed-job.yaml"
# backoffLimitPerIndex is beta from Kubernetes 1.29 and GA in 1.33: check against both ends.
VERSIONS = ["1.29", "1.33", kv.latest_version()]


@pytest.mark.parametrize("version", VERSIONS)
def test_the_indexed_job_is_valid_against_the_kubernetes_schema(version):
    doc = yaml.safe_load(MANIFEST.read_text())
    kv.validate(doc, version, strict=True)
    # Self-test: a misspelled field and a wrong type are caught.
    bad = copy.deepcopy(doc)
    bad["spec"]["completionsMode"] = bad["spec"].pop("completionMode")
    with pytest.raises(kv.ValidationError):
        kv.validate(bad, version, strict=True)
    bad = copy.deepcopy(doc)
    bad["spec"]["completions"] = "sixteen"
    with pytest.raises(kv.ValidationError):
        kv.validate(bad, version, strict=True)


def test_every_index_renders_its_own_shard_of_the_job():
    doc = yaml.safe_load(MANIFEST.read_text())
    spec = doc["spec"]
    assert spec["completionMode"] == "Indexed"
    n = spec["completions"]
    (container,) = spec["template"]["spec"]["containers"]
    command = " ".join(container["command"] + container["args"])
    m = re.search(r'--shard "\$JOB_COMPLETION_INDEX/(\d+)"', command)
    assert m, command
    assert int(m.group(1)) == n, "the shard count must equal the job's completions"
    assert "--resume" in command  # a retried index skips the frames whose files verify
    mounts = {v["mountPath"] for v in container["volumeMounts"]}
    assert "/out" in mounts and "--out /out" in command
