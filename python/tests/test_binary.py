"""The session fixtures work: the binary runs and a small run leaves its logs."""

from conftest import run_peerrl


def test_a_small_run_writes_its_logs(peerrl_bin, td3_bc_run):
    assert "peerrl" in run_peerrl(peerrl_bin, "--version")
    for name in ["config.toml", "train.csv", "eval.csv", "summary.json"]:
        assert (td3_bc_run / name).is_file(), name
