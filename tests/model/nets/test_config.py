"""Model configs: shipped TOML files and their bases (extends), strict keys and types, errors that name the file and
line, dict round trip."""

from __future__ import annotations

from pathlib import Path

import pytest

from gesturecast.model.core.errors import GesturecastError, InputFileError
from gesturecast.model.nets.config import ModelConfig, load_config, shipped_configs


def test_paper_config_holds_the_paper_sizes() -> None:
    cfg = load_config("paper")
    assert cfg.name == "paper"
    assert (
        cfg.speech_encoder.in_dim,
        cfg.speech_encoder.channels,
        cfg.speech_encoder.kernel_1,
        cfg.speech_encoder.kernel_2,
        cfg.speech_encoder.out_dim,
        cfg.speech_encoder.dropout,
    ) == (81, 64, 3, 31, 64, 0.2)
    assert cfg.speech_encoder.receptive_field == 33
    assert (
        cfg.style_encoder.conv_channels,
        cfg.style_encoder.kernel,
        cfg.style_encoder.gru_size,
        cfg.style_encoder.latent_dim,
        cfg.style_encoder.dropout,
    ) == (512, 3, 512, 64, 0.2)
    assert (cfg.generator.gru_size, cfg.generator.layers) == (1024, 2)
    train = cfg.train
    assert (
        train.lr,
        train.lr_decay,
        train.decay_every,
        train.batch,
        train.window,
        train.style_min,
        train.style_max,
        train.steps,
    ) == (1e-4, 0.995, 1000, 32, 128, 128, 256, 100000)
    assert (cfg.data.root_joint, cfg.data.fps) == ("Spine2", 30)


def test_paper_file_equals_the_dataclass_defaults() -> None:
    assert load_config("paper").to_dict() == ModelConfig(name="paper").to_dict()


def test_small_and_default_configs() -> None:
    small = load_config("small")
    assert small.name == "small"
    assert (small.style_encoder.conv_channels, small.style_encoder.gru_size, small.generator.gru_size) == (
        128,
        128,
        256,
    )
    assert small.speech_encoder == load_config("paper").speech_encoder
    default = load_config("default")
    assert (default.speech_encoder, default.style_encoder) == (small.speech_encoder, small.style_encoder)
    assert default.generator.gru_size == small.generator.gru_size and default.generator.choice_dim > 0
    assert default.name == "default" and default.data.root_joint == "Chest"  # the procedural humanoid's spine
    assert {"paper", "small", "default"} <= set(shipped_configs())


def test_dict_round_trip_uses_plain_types() -> None:
    cfg = load_config("small")
    data = cfg.to_dict()
    assert isinstance(data["data"]["drop"], list)
    assert ModelConfig.from_dict(data) == cfg


def test_load_from_path_and_defaults_fill_missing_keys(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text("[generator]\ngru_size = 32\n\n[train]\nlr = 1\n", encoding="utf-8")
    cfg = load_config(path)
    assert cfg.name == "mine" and cfg.generator.gru_size == 32 and cfg.train.lr == 1.0
    assert isinstance(cfg.train.lr, float) and cfg.generator.layers == 2
    assert load_config(str(path)) == cfg


def test_unknown_key_names_file_key_and_line(tmp_path: Path) -> None:
    path = tmp_path / "typo.toml"
    path.write_text('name = "x"\n[train]\nlr = 1e-4\nbatchsize = 8\n', encoding="utf-8")
    with pytest.raises(InputFileError) as caught:
        load_config(path)
    assert str(caught.value) == f"{path}:4: unknown key 'train.batchsize'"


def test_unknown_table_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "table.toml"
    path.write_text("[optimiser]\nlr = 1\n", encoding="utf-8")
    with pytest.raises(InputFileError, match=r"table\.toml:1: unknown key 'optimiser'"):
        load_config(path)


def test_bad_toml_names_the_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text('name = "x"\n[train\nlr = 1\n', encoding="utf-8")
    with pytest.raises(InputFileError) as caught:
        load_config(path)
    assert str(caught.value).startswith(f"{path}:2: invalid TOML")


@pytest.mark.parametrize(
    "text, problem",
    [
        ('[generator]\ngru_size = "big"\n', "'generator.gru_size' must be an integer"),
        ("[generator]\nlayers = 1.5\n", "'generator.layers' must be an integer"),
        ('[data]\ndrop = "*End"\n', "'data.drop' must be a list of strings"),
        ("[train]\nwindow = 300\n", "window <= style_min"),
        ("[speech_encoder]\ndropout = 1.0\n", "dropout must be in"),
        ("generator = 3\n", "'generator' must be a table"),
        ("[loss]\nchoice_prior_kl = 1\n", "'loss.choice_prior_kl' must be true or false"),
        ("[loss]\nchoice_prior_kl = true\n", "loss.choice_prior_kl needs a learned choice prior"),
    ],
)
def test_bad_values_are_input_errors(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(InputFileError, match="bad.toml") as caught:
        load_config(path)
    assert problem in str(caught.value)


def test_missing_file_and_unknown_name(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match="no such file"):
        load_config(tmp_path / "absent.toml")
    with pytest.raises(GesturecastError, match="no config named 'huge'.*paper"):
        load_config("huge")


def test_default_config_equals_the_one_stored_in_the_shipped_model() -> None:
    # default.toml only says what it changes from small.toml: resolved, it must be the config the model was trained with
    from importlib.resources import files

    from gesturecast.model.nets.checkpoint import load_checkpoint

    stored = load_checkpoint(Path(str(files("gesturecast.model") / "assets" / "default.pt")))["config"]
    assert load_config("default").to_dict() == stored
    assert ModelConfig.from_dict(stored) == load_config("default")


def test_extends_applies_only_the_changes_and_keeps_its_own_name(tmp_path: Path) -> None:
    path = tmp_path / "wide.toml"
    path.write_text('extends = "small"\n[generator]\ngru_size = 512\n[data]\ndrop = ["*End"]\n', encoding="utf-8")
    cfg, small = load_config(path), load_config("small")
    assert cfg.name == "wide" and cfg.generator.gru_size == 512 and cfg.data.drop == ("*End",)
    assert cfg.generator.layers == small.generator.layers and cfg.style_encoder == small.style_encoder
    assert cfg.train == small.train and cfg.data.root_joint == small.data.root_joint


def test_extends_a_file_beside_it_recursively(tmp_path: Path) -> None:
    (tmp_path / "base.toml").write_text('extends = "default"\n[train]\nbatch = 4\n', encoding="utf-8")
    (tmp_path / "sub").mkdir()
    child = tmp_path / "sub" / "child.toml"
    child.write_text('extends = "../base.toml"\nname = "kid"\n[train]\nsteps = 7\n', encoding="utf-8")
    cfg, default = load_config(child), load_config("default")
    assert (cfg.name, cfg.train.batch, cfg.train.steps) == ("kid", 4, 7)
    assert cfg.train.lr_decay == default.train.lr_decay and cfg.loss == default.loss


def test_extends_cycle_and_unknown_base_name_the_file_and_line(tmp_path: Path) -> None:
    first, second = tmp_path / "first.toml", tmp_path / "second.toml"
    first.write_text('name = "a"\nextends = "second.toml"\n', encoding="utf-8")
    second.write_text('extends = "first.toml"\n', encoding="utf-8")
    with pytest.raises(InputFileError) as caught:
        load_config(first)
    assert str(caught.value) == f"{second}:1: 'extends' makes a cycle: first.toml -> second.toml -> first.toml"
    itself = tmp_path / "itself.toml"
    itself.write_text('extends = "itself.toml"\n', encoding="utf-8")
    with pytest.raises(InputFileError, match="makes a cycle: itself.toml -> itself.toml"):
        load_config(itself)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text('name = "u"\nextends = "huge"\n[train]\nlr = 1\n', encoding="utf-8")
    with pytest.raises(InputFileError, match=r"unknown\.toml:2: 'extends' names no config 'huge' \(shipped: .*small"):
        load_config(unknown)
    missing = tmp_path / "missing.toml"
    missing.write_text('extends = "nowhere/base.toml"\n', encoding="utf-8")
    with pytest.raises(InputFileError, match=r"missing\.toml:1: 'extends': no such file .*nowhere"):
        load_config(missing)
    bad = tmp_path / "bad.toml"
    bad.write_text("extends = 3\n", encoding="utf-8")
    with pytest.raises(InputFileError, match=r"bad\.toml:1: 'extends' must be the name or path of a config"):
        load_config(bad)


def test_a_config_that_extends_is_still_strict(tmp_path: Path) -> None:
    path = tmp_path / "typo.toml"
    path.write_text('extends = "small"\n[train]\nbatchsize = 8\n', encoding="utf-8")
    with pytest.raises(InputFileError) as caught:
        load_config(path)
    assert str(caught.value) == f"{path}:3: unknown key 'train.batchsize'"
    nested = tmp_path / "nested.toml"
    nested.write_text('[train]\nextends = "small"\n', encoding="utf-8")
    with pytest.raises(InputFileError, match=r"nested\.toml:2: unknown key 'train.extends'"):
        load_config(nested)
