"""docs/python.md's example runs: TD3+BC trained on a D4RL file, then rolled out in Gymnasium's
own Hopper-v5 (here on a small dataset, for a few steps)."""

import re

import peerrl
import pytest

from conftest import REPO


@pytest.mark.skipif("Hopper-v5" not in peerrl.env_ids(), reason="built without MuJoCo")
def test_the_example_trains_and_rolls_out_in_gymnasiums_hopper(hopper_random, tmp_path, capsys):
    text = (REPO / "docs" / "python.md").read_text()
    example = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    for old, new in [
        ('"presets/', f'"{REPO}/presets/'),
        ('"datasets/hopper-medium-v2.hdf5"', f'"{hopper_random}"'),
        ('"runs/td3-bc-hm"', f'"{tmp_path}/td3-bc-hm"'),
        ("steps=100_000", "steps=20, eval_episodes=1, batch_size=32, td3={'hidden': [16, 16]}"),
    ]:
        assert old in example, old
        example = example.replace(old, new)
    exec(compile(example, "docs/python.md", "exec"), {})
    assert re.search(r"^return -?\d+\.\d$", capsys.readouterr().out, re.M)
    assert (tmp_path / "td3-bc-hm" / "summary.json").exists()
