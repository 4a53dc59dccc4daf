"""A user's own policy model from one file: this file defines and registers a small torch model,
trains it for one epoch through ``learned_prior.train``, and runs it closed loop from a scenario
YAML with ``controller: policy`` and this file as its ``policy.plugins`` entry."""
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from hybrid_ctrl.episode import run_episode
from hybrid_ctrl.scenario import load_scenario
from hybrid_ctrl.scripted import open_posture
from learned_prior.checkpoint import read_checkpoint
from learned_prior.preprocess import Samples, Split
from learned_prior.registry import register_model
from learned_prior.train import TrainConfig, train
from plant.hand_model import joint_table
from plant.skin_layout import load_layout

NAME = "test-mean-pool-mlp"


@dataclass(frozen=True)
class MeanPoolConfig:
    name: str = NAME
    num_taxels: int = 384
    use_labels: bool = True
    hidden: int = 32


@register_model(NAME, MeanPoolConfig)
class MeanPoolMlp(nn.Module):
    """Taxels mean-pooled to (3,), joints (16) and labels (6) -> MLP -> 16 joint targets, rad."""

    def __init__(self, config: MeanPoolConfig, graph=None):
        super().__init__()
        self.config = config
        inputs = 3 + 16 + (6 if config.use_labels else 0)
        self.net = nn.Sequential(nn.Linear(inputs, config.hidden), nn.ReLU(), nn.Linear(config.hidden, 16))
        for key in ("joints", "target"):
            self.register_buffer(f"{key}_mean", torch.zeros(16))
            self.register_buffer(f"{key}_std", torch.ones(16))

    @torch.no_grad()
    def set_normalization(self, tactile, joints, target):
        for key, x in (("joints", joints), ("target", target)):
            getattr(self, f"{key}_mean").copy_(x.mean(0))
            getattr(self, f"{key}_std").copy_(x.std(0).clamp_min(1e-3))

    def forward(self, tactile, joints, labels):
        parts = [tactile.mean(1), (joints - self.joints_mean) / self.joints_std]
        if self.config.use_labels:
            parts.append(labels)
        return self.net(torch.cat(parts, 1)) * self.target_std + self.target_mean


def tiny_split(num_taxels: int, count: int = 64) -> Split:
    """Joint vectors near the open posture, the target a little further closed, light touch."""
    rng = np.random.default_rng(0)
    joints = open_posture() + rng.uniform(-0.05, 0.05, (count, 16))
    samples = [Samples(rng.uniform(0, 0.2, (n, num_taxels, 3)).astype(np.float32), joints[k:k + n],
                       np.tile([1.0, 0, 0, 1, 1, 0], (n, 1)), joints[k:k + n] + 0.02, np.zeros(n, int))
               for k, n in ((0, count - 16), (count - 16, 16))]
    return Split(samples[0], samples[1], ["sponge/0"], ["sponge/0"], [])


def test_a_users_model_trains_and_drives_the_hand_through_controller_policy(tmp_path):
    layout = load_layout("paper-384")
    summary = train(TrainConfig(model=NAME, out=str(tmp_path / "run"), epochs=1, lr=1e-3, batch=16, device="cpu",
                                progress=False, tensorboard=False, plugins=[__file__]),
                    tiny_split(layout.num_taxels), layout, log=lambda *a: None)
    assert summary["model"] == NAME and summary["epochs_run"] == 1
    assert read_checkpoint(summary["best"])["model"] == {"name": NAME, "num_taxels": 384, "use_labels": True,
                                                         "hidden": 32}

    path = tmp_path / "mine.yaml"  # the user's scenario: the checkpoint and the file that registers its model
    path.write_text(f"controller: policy\nduration: 1.0\nrecording: false\nstation: {{object: sponge}}\n"
                    f"policy: {{checkpoint: '{summary['best']}', plugins: ['{__file__}']}}\n")
    scenario = load_scenario(path)
    assert scenario.policy.plugins == [__file__]
    result = run_episode(scenario, record=True)
    assert result["controller"] == "policy" and result["policy_checkpoint"] == summary["best"]
    assert result["policy_updates"] >= 99 and result["policy_holds"] == 0  # one pass per 10 ms
    commanded = result["trajectory"]["q_commanded"]
    lower = np.array([j["lower"] for j in joint_table()])
    upper = np.array([j["upper"] for j in joint_table()])
    assert np.all(np.isfinite(commanded))
    assert np.all(commanded >= lower - 1e-9) and np.all(commanded <= upper + 1e-9)
    assert np.ptp(commanded[1:], axis=0).max() > 1e-4  # the model's predictions moved the command
