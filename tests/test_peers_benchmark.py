"""benchmarks/peers.py at a tiny size: the peers import, tune, run and print.

The numbers are the benchmark's (README, "Beyond the paper"); this checks the code runs,
on the same tables for every policy, with the SMPyBandits patch for SciPy 1.17.
"""

import importlib.util
from pathlib import Path

import pytest

pytest.importorskip("mabwiser")
pytest.importorskip("SMPyBandits")

PEERS = Path(__file__).resolve().parents[1] / "benchmarks" / "peers.py"


def _peers():
    spec = importlib.util.spec_from_file_location("peers_benchmark", PEERS)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_peers_benchmark_runs_at_a_tiny_size(capsys):
    peers = _peers()
    out = peers.bench_bandits(seeds=2, tune_seeds=1, n_arms=4, budget=30,
                              libraries=["mabwiser", "smpybandits"])  # fmt: skip
    assert set(out) == {"gaussian", "bimodal", "heavy-tailed"}
    for fam in out.values():
        libraries = {name.split()[0] for name in fam if name not in ("tuned", "np.argmax loop")}
        assert libraries == {"evalloc", "mabwiser", "smpybandits"}
        for name, row in fam.items():
            if name == "tuned":
                continue
            assert row["us_per_pull"] > 0
            if "mean" in row:
                assert row["n"] == 2 and row["mean"] >= 0 and row["median"] >= 0
        assert fam[peers.REFERENCE]["diff"] == 0.0
    peers.print_bandits(out, 4, 30)
    assert "| evalloc moderated-ie | 2 |" in capsys.readouterr().out


def test_smpybandits_gets_scipy_s_old_beta_quantile_name():
    from scipy import special

    policies = _peers().smpybandits()
    assert special.btdtri is special.betaincinv or hasattr(special, "btdtri")
    assert hasattr(policies, "UCBalpha")
