"""What a record says made it, and the numeric code paths every process is pinned to."""

import os
import subprocess
import sys
from pathlib import Path

from intersection_adapt import provenance

ROOT = Path(__file__).resolve().parent.parent

#: one forward and backward pass of a 5-member stacked 16-1024-2 network on fixed inputs; its
#: bytes' SHA-256 (first 16 digits) under the pinned paths, per host CPU model. The pin gives one
#: path per host but not one across these two (docs/reliability.md); on the Intel host the
#: unpinned paths (MKL_CBWR=AUTO, ATEN_CPU_CAPABILITY=avx512) give e5854f95cca812d0
UPDATE = """
import hashlib, numpy as np, torch as th
from intersection_adapt.agents.ensemble import StackedQ
th.set_num_threads(1)
rng = np.random.default_rng(0)
K, B, D, H = 5, 64, 16, 1024
def f32(*shape):
    return th.from_numpy(rng.standard_normal(shape).astype(np.float32) * 0.1)
q = StackedQ([f32(K, H, D), f32(K, 2, H)], [f32(K, H, 1), f32(K, 2, 1)])
acts = q.activations(f32(K, B, D))
g = th.ones_like(acts[-1]) / B  # the backward as the stacked update wrote it out (to 7f0d7b2)
grad_w1 = th.bmm(g, acts[1].transpose(1, 2))
g = th.bmm(q.weights[1].transpose(1, 2), g)
th.ops.aten.threshold_backward.grad_input(g, acts[1], 0, grad_input=g)
grad_w0 = th.bmm(g, acts[0].transpose(1, 2))
digest = hashlib.sha256()
for t in (acts[-1], grad_w0, grad_w1):
    digest.update(t.numpy().tobytes())
print(digest.hexdigest()[:16], th.backends.cpu.get_cpu_capability())
"""
PINNED_UPDATE = {
    "Intel(R) Xeon(R) Processor": "30b791cb5d95ded6",  # AVX-512 with AMX, 2026-12-17
    "AMD EPYC": "eec3edcc944f8d18",  # AVX2 only, 2026-12-19
}


def _python(code: str, **env: str) -> str:
    clean = {k: v for k, v in os.environ.items() if k not in provenance.NUMERIC_PATHS}
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        env=clean | env,
        capture_output=True,
        text=True,
        check=True,
    )
    return out.stdout.strip()


def test_importing_the_package_pins_mkl_and_aten_to_avx2() -> None:
    """A fresh process that imports the package runs ATen's AVX2 kernels and MKL's AVX2 branch:
    its bits are those of the paths set by hand, not MKL's other branch, and on a host
    measured before, the bits measured there (removing the pin changes them on an AVX-512
    host; on an AVX2-only host the pin is the default, and the next test sees it set)."""
    digest, capability = _python(UPDATE).split()
    assert capability == "AVX2"
    assert digest == _python(UPDATE, **provenance.NUMERIC_PATHS).split()[0]
    assert digest != _python(UPDATE, MKL_CBWR="COMPATIBLE").split()[0]
    model = provenance.cpu().rpartition(" (")[0]
    if model in PINNED_UPDATE:
        assert digest == PINNED_UPDATE[model]


def test_a_users_own_numeric_setting_wins() -> None:
    code = "import os, intersection_adapt\nprint(*(os.environ[k] for k in ('MKL_CBWR', "
    code += "'ATEN_CPU_CAPABILITY')))"
    assert _python(code) == "AVX2 avx2"
    assert _python(code, MKL_CBWR="COMPATIBLE") == "COMPATIBLE avx2"


def test_every_record_names_its_numeric_paths_and_cpu() -> None:
    got = provenance.versions()
    assert {"MKL_CBWR", "ATEN_CPU_CAPABILITY", "torch cpu capability", "cpu"} <= set(got)
    assert got["MKL_CBWR"] == os.environ["MKL_CBWR"]
    assert got["cpu"].endswith(")") and "(" in got["cpu"]
    # a record of a process without torch (an analysis) names none and does not load it
    code = "import sys\nfrom intersection_adapt import provenance\n"
    code += "print(provenance.versions()['torch cpu capability'], 'torch' in sys.modules)"
    assert _python(code) == "not loaded False"


def test_a_checkout_that_moves_under_a_run_makes_its_record_dirty(monkeypatch) -> None:
    """A record names the commit the process started from; if HEAD has moved since (a commit
    made while a long run went on in the same tree), it is dirty: its code is no one commit's."""
    start, later = {"commit": "a" * 40, "dirty": False}, {"commit": "b" * 40, "dirty": False}
    monkeypatch.setattr(provenance, "_START", start)
    monkeypatch.setattr(provenance, "_checkout", lambda: dict(start))
    assert provenance.provenance() == start
    monkeypatch.setattr(provenance, "_checkout", lambda: dict(later))
    assert provenance.provenance() == {"commit": "a" * 40, "dirty": True}
    monkeypatch.setattr(provenance, "_checkout", lambda: {"commit": "a" * 40, "dirty": True})
    assert provenance.provenance()["dirty"] is True  # edited since, as before


def test_importing_the_package_asks_git_nothing_and_a_command_notes_its_start() -> None:
    code = "import subprocess\n"
    code += "real = subprocess.run\n"
    code += "asked = []\n"
    code += "subprocess.run = lambda *a, **k: asked.append(a) or real(*a, **k)\n"
    code += "import intersection_adapt.study, intersection_adapt.train\n"
    code += "from intersection_adapt import cli, provenance as p\n"
    code += "print(len(asked), p._START is None, end=' ')\n"
    code += "cli.run_cli(lambda argv: 0, [])\n"
    code += "print(p._START == p._checkout(), len(asked) > 0)"
    assert _python(code) == "0 True True True"
