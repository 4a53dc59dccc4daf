"""The policy-model registry: built-ins by name, plugins by file or module, clear errors for
unknown names, and the policy config's validation of plugins and checkpoints."""
import textwrap
from dataclasses import dataclass

import pytest
import torch

from learned_prior import models, registry
from learned_prior.checkpoint import CheckpointError, load_checkpoint, read_checkpoint, save_checkpoint, write_checkpoint
from learned_prior.config import PolicyConfig, validate_policy
from learned_prior.registry import (PluginError, PolicyModel, build_model, load_plugin, load_plugins, make_config,
                                    model_names, register_model, registered)
from plant.config import ConfigError

PLUGIN = '''
from dataclasses import dataclass
from typing import Tuple

import torch
from torch import nn

from learned_prior.models import NormalizedModel
from learned_prior.registry import register_model

RUNS = []  # one entry per execution of this file


@dataclass(frozen=True)
class LinearConfig:
    name: str = "{name}"
    num_taxels: int = 384
    use_labels: bool = True
    widths: Tuple[int, ...] = (8,)


@register_model("{name}", LinearConfig)
class Linear(NormalizedModel):
    def __init__(self, config, graph=None):
        super().__init__()
        self.config = config
        self.saw_graph = graph is not None
        self.fc = nn.Linear(3 + 16 + 6, 16)

    def forward(self, tactile, joints, labels):
        x = torch.cat([tactile.mean(1), (joints - self.joints_mean) / self.joints_std, labels], 1)
        return self.fc(x) * self.target_std + self.target_mean


RUNS.append(1)
'''


def _write_plugin(directory, name, module="my_models"):
    path = directory / f"{module}.py"
    path.write_text(textwrap.dedent(PLUGIN.replace("{name}", name)))
    return path


def test_the_built_in_models_are_registered_under_their_names(layout):
    assert set(models.MODELS) <= set(model_names())
    entry = registered("gcn-compact")
    assert entry.model_class is models.TactileJointModel and entry.config_class is models.ModelConfig
    assert make_config("model-ii", 384) == models.model_config("model-ii", 384)
    a = build_model("gcn-compact", layout, fc=(16,))
    assert type(a) is models.TactileJointModel and a.config == models.model_config("gcn-compact", 384, fc=(16,))
    assert isinstance(a, PolicyModel)
    assert not hasattr(models, "build_model") and not hasattr(models, "build_from_config")  # one builder: here


def test_unknown_names_and_fields_are_clear_errors(layout):
    with pytest.raises(KeyError, match=r"no model named 'model-v'; known: model-i, .*gcn-compact"):
        build_model("model-v", layout)
    with pytest.raises(ValueError, match=r"'gcn-compact' \(ModelConfig\) has no field\(s\) widths; its fields: name"):
        make_config("gcn-compact", 384, widths=(3,))


def test_a_plugin_file_registers_its_model_once_and_it_round_trips(tmp_path, layout):
    path = _write_plugin(tmp_path, "plugin-linear")
    (module,) = load_plugins([str(path)])
    assert "plugin-linear" in model_names() and module.RUNS == [1]
    assert load_plugin(str(path)) is module and module.RUNS == [1]  # imported once
    model = build_model("plugin-linear", layout, widths=[4, 2])
    assert model.config.widths == (4, 2) and model.saw_graph and isinstance(model, PolicyModel)
    model.set_normalization(torch.rand(10, 384, 3), torch.rand(10, 16), torch.rand(10, 16) + 1)
    ckpt_path = save_checkpoint(tmp_path / "linear.pt", model, layout)
    raw = torch.load(ckpt_path, weights_only=True)
    assert raw["model"] == {"name": "plugin-linear", "num_taxels": 384, "use_labels": True, "widths": [4, 2]}
    loaded, _ = load_checkpoint(ckpt_path, layout, "plugin-linear")
    assert type(loaded) is type(model) and loaded.config == model.config and not loaded.training
    x = (torch.rand(2, 384, 3), torch.rand(2, 16), torch.rand(2, 6))
    torch.testing.assert_close(loaded(*x), model.eval()(*x), atol=0, rtol=0)


def test_a_plugin_module_by_name(tmp_path, monkeypatch):
    _write_plugin(tmp_path, "plugin-by-module", module="plugin_models_by_name")
    monkeypatch.syspath_prepend(str(tmp_path))
    module = load_plugin("plugin_models_by_name")
    assert module.__name__ == "plugin_models_by_name" and "plugin-by-module" in model_names()


def test_plugins_that_do_not_import_are_clear_errors(tmp_path):
    with pytest.raises(PluginError, match=r"'nope\.py': no such file"):
        load_plugin("nope.py")
    with pytest.raises(PluginError, match=r"'no_such_module_anywhere': no such file, and not an importable module"):
        load_plugin("no_such_module_anywhere")
    broken = tmp_path / "broken.py"
    broken.write_text("raise RuntimeError('half written')\n")
    with pytest.raises(PluginError, match=r"broken\.py' failed to import: RuntimeError: half written"):
        load_plugin(str(broken))


def test_register_model_checks_what_it_is_given():
    @dataclass
    class NoTaxels:
        name: str = "x"
        use_labels: bool = True

    with pytest.raises(TypeError, match="NoTaxels lacks the field.*num_taxels"):
        register_model("no-taxels", NoTaxels)
    with pytest.raises(TypeError, match="has no field.*depth"):
        register_model("bad-default", models.ModelConfig, depth=3)
    with pytest.raises(TypeError, match="not a torch.nn.Module"):
        register_model("not-a-module", models.ModelConfig)(object)
    with pytest.raises(ValueError, match="'gcn-compact' is already registered to learned_prior.models.TactileJointModel"):
        register_model("gcn-compact", models.ModelConfig)(torch.nn.Linear)


def test_a_checkpoint_of_an_unregistered_model_names_it_and_the_known_ones(tmp_path, layout):
    torch.manual_seed(0)
    model = build_model("gcn-compact", layout, fc=(16,))
    ckpt = read_checkpoint(save_checkpoint(tmp_path / "a.pt", model, layout, {"plugins": ["theirs.py"]}))
    ckpt["model"]["name"] = "someone-elses"
    path = write_checkpoint(tmp_path / "b.pt", ckpt)
    with pytest.raises(CheckpointError, match=r"holds model 'someone-elses', which is not registered \(it was "
                                              r"trained with the plugins theirs\.py\); registered: model-i, "):
        load_checkpoint(path, layout)
    with pytest.raises(ConfigError, match=r"s\.yaml: policy\.checkpoint: .*'someone-elses', which is not "
                                          r"registered .*policy\.plugins"):
        validate_policy(PolicyConfig(checkpoint=str(path)), "paper-384", "s.yaml")


def test_validate_policy_imports_the_plugins_and_names_a_bad_one(tmp_path, layout):
    path = _write_plugin(tmp_path, "plugin-validated", module="validated_models")
    with pytest.raises(ConfigError, match=r"s\.yaml: policy\.plugins\[1\]: plugin 'missing\.py': no such file"):
        validate_policy(PolicyConfig(plugins=[str(path), "missing.py"]), "paper-384", "s.yaml")
    assert "plugin-validated" in model_names()  # the first was imported
    with pytest.raises(ConfigError, match=r"policy\.plugins\[0\]: expected a file or module name"):
        validate_policy(PolicyConfig(plugins=[""]), "paper-384", "s.yaml")
    assert registry.registered("plugin-validated").config_class.__name__ == "LinearConfig"
