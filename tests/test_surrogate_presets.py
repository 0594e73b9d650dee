"""Pipeline presets: TOML files validated on load against one schema, errors that name the key,
defaults equal to the settings classes', closure data builders that plug in, the CLI's lists."""
from __future__ import annotations

import dataclasses

import pytest

from bedsorting.cli import main
from bedsorting.surrogate import builders
from bedsorting.surrogate.builders import FEATURE_NAMES, INTERVAL_FIT_KEYS, INTERVAL_KEYS, ClosureDataBuilder
from bedsorting.surrogate.closure_data import ClosureDataSettings
from bedsorting.surrogate.closure_training import ClosureFitSettings, default_training_settings
from bedsorting.surrogate.networks import DERIVED_FEATURES, MATERIAL_INPUTS
from bedsorting.surrogate.pipeline import STAGES
from bedsorting.surrogate.preset import SCHEMA, list_presets, load_preset, schema_table
from bedsorting.surrogate.schema import Key
from bedsorting.surrogate.training import TrainingSettings

SWEEP = {"name": "closure", "base": "case1-scaled", "grid": {"fines.size_ratio": [0.3, 0.4]},
         "set": {"fines.feed_rate": 100.0, "fines.feed_mass_rate": 0.0}}


def preset(**tables):
    return {"sweep": [dict(SWEEP)], **tables}


def test_shipped_presets_load_and_round_trip_through_toml(tmp_path):
    assert set(list_presets()) >= {"tiny", "quick", "paper-small"}
    for name in list_presets():
        p = load_preset(name)
        assert p.name == name and p.description == list_presets()[name] and p.sweeps
        path = tmp_path / f"{name}.toml"
        path.write_text(p.to_toml(), encoding="utf-8")
        again = load_preset(path)
        assert again.to_dict() == p.to_dict() and again.name == name


def test_tiny_preset_values():
    p = load_preset("tiny")
    assert p["sections.n_z"] == 100 and p["sections.hidden"] == (8, 8) and p["closure_fit.hidden"] == (8, 8)
    assert p.closure_sweeps() == ("closure", "heldout") and p.builder.name == "dem-pulses"
    assert p.table("closure_data")["test_sweeps"] == ["heldout"]
    assert p.sweep("closure").grid == {"fines.size_ratio": [0.35, 0.4, 0.45]}
    assert p.sweep("heldout").grid == {"fines.size_ratio": [0.425]}
    assert p.table("closure_training")["optimizer"] == "adam" and p.table("closure_training")["max_steps"] == 200
    assert p.table("section_training")["max_steps"] == 5


def test_schema_defaults_are_the_settings_classes_defaults():
    """A change of a settings class (fields or defaults) must show up in the schema, and back."""
    def defaults(cls, prefix):
        return {f"{prefix}.{f.name}": (tuple(f.default) if isinstance(f.default, tuple) else f.default)
                for f in dataclasses.fields(cls)}

    closure_training = {f"closure_training.{k}": v for k, v in default_training_settings().to_dict().items()}
    section_training = {f"section_training.{k}": v for k, v in TrainingSettings(weight_decay=1e-5).to_dict().items()}
    for keys, expected in ((SCHEMA["closure_training"], closure_training),
                           (SCHEMA["section_training"], section_training),
                           (INTERVAL_FIT_KEYS, defaults(ClosureFitSettings, "closure_fit")),
                           (INTERVAL_KEYS, defaults(ClosureDataSettings, "closure_data"))):
        assert {k.name: k.default for k in keys} == expected
    assert FEATURE_NAMES == MATERIAL_INPUTS + DERIVED_FEATURES


@pytest.mark.parametrize("data, message", [
    ({"sweeps": []}, "unknown table(s) sweeps; valid: pipeline, sweep"),
    ({"sections": {"n_zz": 5}}, "unknown key 'sections.n_zz' in [sections]; valid: sections.enabled"),
    ({"sections": {"n_z": 0}}, "key 'sections.n_z': invalid value 0; valid: an integer >= 1"),
    ({"closure_fit": {"hidden": [16, "a"]}}, "key 'closure_fit.hidden'"),
    ({"closure_fit": {"features": ["size_ratio", "colour"]}}, "each one of 'size_ratio'"),
    ({"closure_training": {"optimizer": "sgd"}}, "valid: one of 'lbfgs', 'adam'"),
    ({"closure_data": {"builder": "nope"}}, "unknown closure data builder 'nope'; valid: dem-intervals"),
    ({"closure_data": {"min_fines": 0}}, "key 'closure_data.min_fines': invalid value 0"),
    ({"closure_data": {"sweeps": ["closure", "other"]}}, "key 'closure_data.sweeps': no sweep named 'other'"),
    ({"sections": {"bridging": "closure"}}, "give both or neither"),
])
def test_bad_preset_is_refused_naming_the_key(data, message):
    with pytest.raises(ValueError) as err:
        load_preset(preset(**data))
    assert message in str(err.value)


@pytest.mark.parametrize("sweep, message", [
    ({"name": "../up"}, "key 'sweep.name': '../up' is not a plain folder name"),
    ({"colour": 1}, "unknown key 'sweep.colour' in [sweep]; valid: sweep.name, sweep.base"),
    ({"set": {"fines.colour": 1}}, "[[sweep]] 'closure': sweep point size_ratio=0.3: unknown config key 'fines.colour'"),
    ({"grid": {"fines.size_ratio": 0.3}}, "expected a non-empty list"),
    ({"base": "no-such-preset"}, "unknown preset 'no-such-preset'"),
])
def test_bad_sweep_is_refused_naming_the_key(sweep, message):
    with pytest.raises(ValueError) as err:
        load_preset({"sweep": [{**SWEEP, **sweep}]})
    assert message in str(err.value)


def test_preset_needs_a_sweep_and_a_valid_file(tmp_path):
    with pytest.raises(ValueError, match="at least one"):
        load_preset({"pipeline": {"description": "x"}})
    with pytest.raises(ValueError, match="unknown pipeline preset 'nope'; valid: .*tiny"):
        load_preset("nope")
    with pytest.raises(FileNotFoundError):
        load_preset(tmp_path / "missing.toml")
    (tmp_path / "latin1.toml").write_bytes("[pipeline]\ndescription = 'caf\xe9'\n".encode("latin-1"))
    with pytest.raises(ValueError, match="latin1.toml: not UTF-8"):
        load_preset(tmp_path / "latin1.toml")


def test_a_new_closure_data_builder_plugs_in_with_its_own_keys(monkeypatch):
    key = Key("closure_data.pulses_per_row", int, 1, "", "pulses merged into one row", lo=1)
    fit_key = Key("closure_fit.split_floor", float, 0.03, "", "floor of the split's noise", lo=0.0)
    new = ClosureDataBuilder("dem-pulses", "1", "test builder", (key,), build=lambda runs, settings: None,
                             fit_keys=(fit_key,), fit=lambda dataset, fit, training: None)
    monkeypatch.setitem(builders.BUILDERS, new.name, new)
    p = load_preset(preset(closure_data={"builder": "dem-pulses", "pulses_per_row": 3}))
    assert p.builder is new and p.builder_settings() == {"pulses_per_row": 3}
    assert p.table("closure_fit") == {"split_floor": 0.03}
    with pytest.raises(ValueError, match="unknown key 'closure_data.min_fines' in .*closure_data.pulses_per_row"):
        load_preset(preset(closure_data={"builder": "dem-pulses", "min_fines": 3}))
    with pytest.raises(ValueError, match="unknown key 'closure_fit.x_cap' in .*valid: closure_fit.split_floor"):
        load_preset(preset(closure_data={"builder": "dem-pulses"}, closure_fit={"x_cap": 0.9}))
    assert "closure_data.pulses_per_row" in schema_table() and "closure_fit.split_floor" in schema_table()
    with pytest.raises(ValueError, match="already registered"):
        builders.register_builder(new)


def test_schema_table_lists_every_key():
    text = schema_table()
    for keys in list(SCHEMA.values()) + [b.keys + b.fit_keys for b in builders.BUILDERS.values()]:
        for key in keys:
            assert key.name in text


def test_cli_lists_presets_keys_and_stages_from_the_package(capsys):
    assert main(["pipeline", "--presets"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in list_presets())
    assert main(["pipeline", "--keys"]) == 0
    assert "sections.n_z" in capsys.readouterr().out
    assert main(["pipeline", "--show", "--preset", "tiny"]) == 0
    assert '"fines.size_ratio" = [' in capsys.readouterr().out
    assert main(["pipeline", "--preset", "nope", "--show"]) == 1
    assert "valid: closure-saturation, closure-saturation-fast, paper-small, quick, tiny" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["pipeline", "--until", "install"])
    assert "choose from " + ", ".join(f"'{s}'" for s in STAGES) in capsys.readouterr().err


def test_cli_install_without_a_folder_names_the_package_folder(capsys):
    from bedsorting.cli import build_parser
    from bedsorting.cli.pipeline import _install_target
    from bedsorting.surrogate.pipeline import package_data_folder

    args = build_parser().parse_args(["pipeline", "--install"])
    assert _install_target(args) == package_data_folder()
    assert f"installed into the package's closure data folder, {package_data_folder()}" in capsys.readouterr().out
    assert _install_target(build_parser().parse_args(["pipeline", "--install", "elsewhere"])) == "elsewhere"
    assert _install_target(build_parser().parse_args(["pipeline"])) is None
