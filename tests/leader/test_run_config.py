"""The options leader train and leader train-rl share: one definition, one check, old runs still read."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from leader.learning import run_config
from leader.learning import train as train_mod
from leader.rl import train as rl_train

SHIPPED = Path(rl_train.__file__).resolve().parent / "data"


@pytest.mark.parametrize("config", [train_mod.TrainConfig, rl_train.RLConfig])
def test_shared_fields_come_from_run_config(config):
    shared = {f.name: f for f in dataclasses.fields(run_config.RunConfig)}
    own = {f.name: f for f in dataclasses.fields(config)}
    for name, f in shared.items():
        assert own[name].default == f.default and own[name].metadata == f.metadata, name
    assert issubclass(config, run_config.RunConfig)


@pytest.mark.parametrize("config", [train_mod.TrainConfig, rl_train.RLConfig])
@pytest.mark.parametrize("bad", [dict(hours=0.0), dict(checkpoint_minutes=0.0), dict(total_steps=-1),
                                 dict(checkpoint_steps=-1), dict(log_seconds=-1.0)])
def test_both_commands_check_them_alike(config, bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        config(**bad)
    assert config(log_seconds=0.0).log_seconds == 0.0  # 0: log at every chance


@pytest.mark.parametrize("name", ["esac", "smbpo"])
def test_shipped_rl_policies_still_load_their_config(name):
    path = SHIPPED / f"{name}.pt"
    _, meta = rl_train.read_policy(path)
    config = rl_train.saved_config(path, meta)
    assert config.algo == name and config.hours == meta["config"]["hours"]
