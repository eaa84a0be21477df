"""peerrl.train: an offline run configured with the keys of `peerrl train --set`, trained by the
library with the GIL released, its progress on stderr, its summary returned."""

import csv
import json
import signal
import subprocess
import sys
import threading
import tomllib

import peerrl
import pytest

from conftest import REPO

# The settings of conftest's `td3_bc_run`, which the command-line tool trained.
TD3_BC_RUN = dict(
    algo="td3-bc", dataset="lineworld-easy", steps=400, batch_size=64, eval_every=100,
    log_every=100, eval_episodes=2,
)
SMALL_BC = dict(
    algo="bc", dataset="lineworld-easy", steps=200, eval_every=100, log_every=100,
    eval_episodes=1, **{"bc.hidden": [8]},
)


def test_the_clis_settings_make_the_clis_run(td3_bc_run, tmp_path):
    out = tmp_path / "td3-bc"
    summary = peerrl.train({"td3": {"hidden": [32, 32]}}, out=out, quiet=True, **TD3_BC_RUN)
    for name in ["config.toml", "eval.csv"]:
        assert (out / name).read_text() == (td3_bc_run / name).read_text(), name
    checkpoint = "checkpoints/step_000000400.safetensors"
    assert (out / checkpoint).read_bytes() == (td3_bc_run / checkpoint).read_bytes()
    assert summary == json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 400 and summary["env"] == "lineworld"
    assert summary["final_eval"]["returns"] == json.loads(
        (td3_bc_run / "summary.json").read_text()
    )["final_eval"]["returns"]
    assert without_timing(out / "train.csv") == without_timing(td3_bc_run / "train.csv")


def without_timing(train_csv):
    with open(train_csv, newline="") as file:
        rows = list(csv.DictReader(file))
    assert rows and "steps_per_second" in rows[0]
    return [{k: v for k, v in row.items() if k != "steps_per_second"} for row in rows]


def test_a_preset_file_comes_first_and_settings_after_it_with_dotted_keys(tmp_path):
    out = tmp_path / "pic-td3"
    peerrl.train(
        REPO / "presets" / "lineworld-hard.toml", out=out, quiet=True, steps=20, eval_every=20,
        log_every=20, eval_episodes=1, td3={"hidden": [8, 8]}, **{"pic.delta": 2.5},
    )
    config = tomllib.loads((out / "config.toml").read_text())
    assert (config["algo"], config["dataset"], config["steps"]) == ("pic-td3", "lineworld-hard", 20)
    assert config["td3"]["hidden"] == [8, 8]
    assert (config["pic"]["delta"], config["pic"]["k"]) == (2.5, 10)


def test_progress_lines_go_to_sys_stderr(tmp_path, capsys):
    peerrl.train(None, out=tmp_path / "bc", **SMALL_BC)
    captured = capsys.readouterr()
    assert captured.out == ""
    assert "bc: step 100/200 (50%)" in captured.err
    assert "evaluation at step 200: return" in captured.err


def test_bad_settings_are_refused_and_unread_ones_warned_of(tmp_path):
    with pytest.raises(peerrl.PeerrlError, match="unknown setting `no_such_setting`"):
        peerrl.train(None, out=tmp_path / "a", no_such_setting=1)
    with pytest.raises(peerrl.PeerrlError, match="steps"):
        peerrl.train(None, out=tmp_path / "b", steps="many")
    with pytest.raises(TypeError, match="`seed`"):
        peerrl.train(None, out=tmp_path / "c", seed=object())
    with pytest.warns(UserWarning, match="bc does not read `sac_n.num_critics`"):
        peerrl.train(None, out=tmp_path / "d", quiet=True, **SMALL_BC, **{"sac_n.num_critics": 3})


def test_other_python_threads_run_while_it_trains(tmp_path):
    state = {"training": False, "returned": False}

    def train():
        state["training"] = True
        peerrl.train(None, out=tmp_path / "bc", quiet=True, **{**SMALL_BC, "steps": 3000})
        state["returned"] = True

    worker = threading.Thread(target=train)
    worker.start()
    counted = 0
    while not state["returned"] and worker.is_alive():
        counted += state["training"]
    worker.join()
    assert state["returned"]
    # Had the call held the GIL, this thread would have waited out the whole run.
    assert counted > 1000, counted


# A process started from a shell's background job inherits SIGINT ignored, and Python then
# installs no Ctrl-C handler; the run restores Python's own, as an interactive session has it.
STOPPED_RUN = """
import signal, sys, peerrl
signal.signal(signal.SIGINT, signal.default_int_handler)
peerrl.train(None, out=sys.argv[1], algo="bc", dataset="lineworld-easy", steps=10**8,
             eval_every=500, log_every=500, eval_episodes=1, **{"bc.hidden": [8]})
"""


def test_ctrl_c_stops_the_run_at_a_checkpoint_to_resume_from(tmp_path):
    out = tmp_path / "stopped"
    command = [sys.executable, "-c", STOPPED_RUN, str(out)]
    with subprocess.Popen(command, stderr=subprocess.PIPE, text=True) as run:
        # A run that does not stop is killed, so the test fails instead of waiting 10^8 steps.
        watchdog = threading.Timer(120, run.kill)
        watchdog.start()
        try:
            for line in run.stderr:
                if "evaluation at step" in line:
                    run.send_signal(signal.SIGINT)
                    break
            rest = run.stderr.read()
            assert run.wait() != 0
        finally:
            watchdog.cancel()
            run.kill()
    assert "KeyboardInterrupt: stopped on request after step" in rest, rest
    checkpoints = sorted((out / "checkpoints").glob("step_*.json"))
    assert checkpoints and str(checkpoints[-1]) in rest
    assert not (out / "summary.json").exists()
    assert peerrl.Policy.load(out).path == checkpoints[-1]
