"""Huge pages for torch's large CPU tensors change addresses only, never results."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from riskpred.runtime import paths
from riskpred.runtime.allocator import HUGE_PAGES_VARIABLE, request_huge_pages

CHECKPOINT_RUN = paths.REPO_ROOT / "results" / "eth_ucy" / "eth"

# one sampled evaluation batch (64 agents x 2000 samples: tensors of tens of MB, over
# torch's 2 MB huge-page threshold), its per-agent numbers written out exactly
CHILD = """
import sys, torch
from riskpred.experiments.config import EthUcyEvalConfig
from riskpred.experiments.eth_ucy_eval import evaluate_eth_ucy
from riskpred.training.checkpoints import load_model
torch.set_num_threads(1)
model, _ = load_model(sys.argv[1])
cfg = EthUcyEvalConfig(best_of=20, kde_samples=2000, batch_size=64, batch_stride=10_000)
table = evaluate_eth_ucy(model.eval(), "eth", cfg, sys.argv[2], progress=False)
numbers = table[["ade", "fde", "ade_best", "fde_best", "kde_nll", "pred_x_last", "pred_y_last"]]
sys.stdout.write(str(len(table)) + " " + numbers.astype("float64").to_numpy().tobytes().hex())
"""

# three training steps on eth's training split (batch 256), then every weight written out exactly
TRAIN_CHILD = """
import itertools, sys, torch
from riskpred.data.config import eth_ucy_config
from riskpred.data.eth_ucy import load_eth_ucy
from riskpred.data.examples import ExampleBuilder, iterate_batches
from riskpred.model.config import ModelConfig
from riskpred.model.trajectron import Trajectron
from riskpred.training.config import TrainConfig
from riskpred.training.loop import make_optimizers, train_step
torch.set_num_threads(1)
config = eth_ucy_config()
scenes, _ = load_eth_ucy(sys.argv[1], "eth", "train", config)
torch.manual_seed(0)
model = Trajectron(ModelConfig.eth_ucy())
opts, scheds = make_optimizers(model, TrainConfig.eth_ucy())
model.train()
batches = iterate_batches(scenes, "PEDESTRIAN", config, 256, shuffle=True, seed=0, augment=True,
                          builder=ExampleBuilder(scenes, "PEDESTRIAN", config))
for batch in itertools.islice(batches, 3):
    train_step(model, batch, opts, scheds, 1.0)
sys.stdout.write(b"".join(p.detach().numpy().tobytes() for p in model.parameters()).hex())
"""


def _child_env(value: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != HUGE_PAGES_VARIABLE}
    if value is not None:
        env[HUGE_PAGES_VARIABLE] = value
    env["PYTHONPATH"] = os.pathsep.join([str(paths.REPO_ROOT), env.get("PYTHONPATH", "")])
    return env


def test_request_keeps_a_value_the_user_chose():
    assert request_huge_pages({}) == "1"
    chosen = {HUGE_PAGES_VARIABLE: "0"}
    assert request_huge_pages(chosen) == "0" and chosen == {HUGE_PAGES_VARIABLE: "0"}


@pytest.mark.parametrize("value, expected", [(None, "1"), ("0", "0")])
def test_the_command_asks_for_huge_pages_before_torch_allocates(value, expected):
    code = f"import os, riskpred.cli; print(os.environ[{HUGE_PAGES_VARIABLE!r}])"
    out = subprocess.run([sys.executable, "-c", code], env=_child_env(value), capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == expected


def _both(args: list[str]) -> dict[str, str]:
    """stdout of ``python -c args...`` with huge pages off ("0") and on ("1")."""
    outputs = {}
    for value in ("0", "1"):
        done = subprocess.run([sys.executable, "-c", *args], env=_child_env(value), capture_output=True, text=True)
        assert done.returncode == 0, done.stderr[-2000:]
        outputs[value] = done.stdout
    return outputs


def test_sampled_evaluation_is_bit_identical_with_huge_pages(shared_data):
    if not (CHECKPOINT_RUN / "checkpoints").is_dir():
        pytest.skip(f"no committed checkpoint at {CHECKPOINT_RUN}")
    outputs = _both([CHILD, str(CHECKPOINT_RUN), str(shared_data / "eth_ucy")])
    agents = int(outputs["0"].split()[0])
    assert agents == 64, "one full batch was evaluated"
    assert outputs["1"] == outputs["0"], "huge pages changed a per-agent number"


def test_training_steps_are_bit_identical_with_huge_pages(shared_data):
    outputs = _both([TRAIN_CHILD, str(shared_data / "eth_ucy")])
    assert len(outputs["0"]) > 100_000, "the weights were written"
    assert outputs["1"] == outputs["0"], "huge pages changed a trained weight"
