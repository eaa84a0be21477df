"""`peerrl export`: the ONNX model passes ONNX's checker and, run by ONNX Runtime on 1000 dataset
states, gives peerrl's own actions to 1e-5; the safetensors file holds the tensors of the
`nn.Sequential` that docs/export.md shows, which give the same actions in NumPy and, where torch
is installed, loaded into that module with `strict=True`.

Runs of a TD3-family actor (TD3+BC), tanh-Gaussian actors (EDAC; IQL's) and BEAR's scored
samples (ONNX only), each on a small random Hopper-v5 dataset with several observation and action
dimensions and tiny networks. peerrl's actions come from the Python module's `Policy` (installed
by `make python`, which `make test` runs), which acts as `peerrl eval` does."""

import json
import re
import subprocess

import h5py
import numpy as np
import onnx
import onnxruntime
import pytest
from safetensors import safe_open
from safetensors.numpy import load_file

from conftest import REPO, run_peerrl

TOLERANCE = 1e-5
STATES = 1000

# Tiny networks per algorithm, and whether its policy is an nn.Sequential (BEAR's is not).
RUNS = {
    "td3-bc": (["td3.hidden=[32, 32]"], True),
    "edac": (["sac_n.hidden=[32, 32]", "sac_n.num_critics=3"], True),
    "iql": (["iql.hidden=[32, 32]"], True),
    "bear": (["bear.hidden=[32, 32]", "bear.vae_hidden=[32, 32]"], False),
}
SEQUENTIAL = [algo for algo, (_, sequential) in RUNS.items() if sequential]


@pytest.fixture(scope="session")
def hopper_2000(peerrl_bin, tmp_path_factory):
    """2000 transitions of Hopper-v5 (obs 11, act 3) by a random policy, seed 0."""
    out = tmp_path_factory.mktemp("datasets") / "hopper-random-2000.hdf5"
    run_peerrl(
        peerrl_bin, "datasets", "collect", "--env", "Hopper-v5", "--kind", "random",
        "--transitions", "2000", "--seed", "0", "--out", out,
    )
    return out


@pytest.fixture(scope="session")
def dataset_states(hopper_2000):
    """The first 1000 observations of the dataset."""
    with h5py.File(hopper_2000, "r") as f:
        return np.asarray(f["observations"][:STATES], dtype=np.float32)


@pytest.fixture(scope="session")
def hopper_runs(peerrl_bin, hopper_2000, tmp_path_factory):
    """`train(algo)`: the run directory of `algo` trained 300 steps on the dataset, made once."""
    made = {}

    def train(algo):
        if algo not in made:
            out = tmp_path_factory.mktemp("runs") / algo
            settings = [arg for s in RUNS[algo][0] for arg in ("--set", s)]
            run_peerrl(
                peerrl_bin, "train", "--algo", algo, "--dataset", hopper_2000, "--steps", "300",
                *settings, "--set", "batch_size=64", "--set", "eval_every=300",
                "--set", "log_every=100", "--set", "eval_episodes=1", "--out", out, "--quiet",
            )
            made[algo] = out
        return made[algo]

    return train


def exported(peerrl_bin, run, fmt, suffix):
    """Exports `run` in `fmt` next to it and returns the file."""
    out = run.parent / f"{run.name}.{suffix}"
    printed = run_peerrl(peerrl_bin, "export", run, "--format", fmt, "--out", out)
    assert f"wrote {out} ({fmt})" in printed
    return out


@pytest.fixture(scope="session")
def peerrl_actions(dataset_states):
    """`act(run)`: peerrl's own actions on `dataset_states` for the policy of `run`, each state
    standardised with the checkpoint's normaliser and given to the evaluation policy."""
    import peerrl

    return lambda run: np.asarray(peerrl.Policy.load(run).act(dataset_states), np.float32)


def assert_close(actions, expected):
    assert actions.shape == expected.shape
    worst = float(np.max(np.abs(actions - expected)))
    assert worst <= TOLERANCE, f"exported actions differ from peerrl's by {worst}"
    assert np.std(expected) > 1e-3, "the actions barely vary: a weak comparison"


@pytest.mark.parametrize("algo", list(RUNS))
def test_the_onnx_model_checks_and_gives_peerrls_actions(peerrl_bin, hopper_runs, dataset_states,
                                                         peerrl_actions, algo):
    run = hopper_runs(algo)
    path = exported(peerrl_bin, run, "onnx", "onnx")
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    assert model.opset_import[0].version == 17
    (obs,), (action,) = model.graph.input, model.graph.output
    assert (obs.name, action.name) == ("obs", "action")
    obs_shape = obs.type.tensor_type.shape.dim
    assert obs_shape[0].dim_param == "batch" and obs_shape[1].dim_value == 11
    assert action.type.tensor_type.shape.dim[1].dim_value == 3
    metadata = {p.key: p.value for p in model.metadata_props}
    assert metadata["algorithm"] == algo and metadata["max_action"] == "1.0"

    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    expected = peerrl_actions(run)
    actions = session.run(["action"], {"obs": dataset_states})[0]
    assert_close(actions, expected)
    few = session.run(["action"], {"obs": dataset_states[:3]})[0]
    np.testing.assert_allclose(few, expected[:3], rtol=0, atol=TOLERANCE)


def sequential_forward(tensors, activations, obs):
    """The documented nn.Sequential in NumPy: `net.{i}` a Linear (x·Wᵀ + b), its activation, if
    any, the next module."""
    x, index = obs, 0
    for activation in activations:
        x = x @ tensors[f"net.{index}.weight"].T + tensors[f"net.{index}.bias"]
        if activation == "identity":
            index += 1
            continue
        x = np.maximum(x, 0) if activation == "relu" else np.tanh(x)
        index += 2
    return x


@pytest.mark.parametrize("algo", SEQUENTIAL)
def test_the_safetensors_file_holds_the_documented_sequential(peerrl_bin, hopper_runs,
                                                             dataset_states, peerrl_actions, algo):
    run = hopper_runs(algo)
    path = exported(peerrl_bin, run, "torch", "safetensors")
    with safe_open(str(path), "np") as f:
        metadata = f.metadata()
    sizes = json.loads(metadata["layer_sizes"])
    activations = json.loads(metadata["activations"])
    assert sizes == [11, 32, 32, 3]
    assert activations == ["relu", "relu", "tanh"]
    assert metadata["max_action"] == "1.0" and metadata["format"] == "pt"
    assert metadata["sequential"] == (
        "Sequential(Linear(11, 32), ReLU(), Linear(32, 32), ReLU(), Linear(32, 3), Tanh())"
    )
    tensors = load_file(str(path))
    assert {name: t.shape for name, t in tensors.items()} == {
        "net.0.weight": (32, 11), "net.0.bias": (32,),
        "net.2.weight": (32, 32), "net.2.bias": (32,),
        "net.4.weight": (3, 32), "net.4.bias": (3,),
    }
    assert all(t.dtype == np.float32 for t in tensors.values())
    actions = sequential_forward(tensors, activations, dataset_states).astype(np.float32)
    assert_close(actions, peerrl_actions(run))


def documented_actor():
    """The `Actor` module of docs/export.md's PyTorch section, as written there."""
    doc = (REPO / "docs" / "export.md").read_text()
    section = doc.split("## PyTorch", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    namespace = {}
    exec(compile(code, "docs/export.md", "exec"), namespace)
    return namespace["Actor"]


@pytest.mark.parametrize("algo", SEQUENTIAL)
def test_torch_loads_the_file_strictly_into_the_documented_module(peerrl_bin, hopper_runs,
                                                                  dataset_states, peerrl_actions,
                                                                  algo):
    torch = pytest.importorskip("torch")
    from safetensors.torch import load_file as load_torch_file

    run = hopper_runs(algo)
    path = exported(peerrl_bin, run, "torch", "safetensors")
    actor = documented_actor().load(str(path))
    assert isinstance(actor.net, torch.nn.Sequential)
    assert [type(m).__name__ for m in actor.net] == [
        "Linear", "ReLU", "Linear", "ReLU", "Linear", "Tanh",
    ]
    # strict=True refuses a missing or unexpected key; load_state_dict says which.
    result = actor.load_state_dict(load_torch_file(str(path)), strict=True)
    assert not result.missing_keys and not result.unexpected_keys
    with torch.no_grad():
        actions = actor(torch.as_tensor(dataset_states)).numpy()
    assert_close(actions, peerrl_actions(run))


def test_bears_scored_samples_are_refused_as_a_sequential(peerrl_bin, hopper_runs):
    run = hopper_runs("bear")
    done = subprocess.run(
        [str(peerrl_bin), "export", str(run), "--format", "torch", "--out",
         str(run.parent / "bear.safetensors")],
        capture_output=True, text=True,
    )
    assert done.returncode == 1
    assert "--format onnx" in done.stderr and "panicked" not in done.stderr
    assert not (run.parent / "bear.safetensors").exists()
