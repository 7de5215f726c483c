"""The set-up schema: a typo, a wrong type or a missing key in any section is one sentence
naming the field (with the nearest valid name), never a default silently used or a
traceback."""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from labapp.cli import main
from labapp.config import ConfigError
from labapp.errors import UserError
from labapp.schema import choices, hints
from labapp.setup import SetupFile, load_setup, setup_from_dict
from labapp.waveforms import speed_of_sound_mps

PAPER_ROOM = Path("sessions/paper-room.toml")
BASE = tomllib.loads(PAPER_ROOM.read_text())


def _sections(cls: type = SetupFile, prefix: str = "") -> list[tuple[str, type]]:
    """Every table of the file with its dataclass: room, ranging.chirp, device, ..."""
    found = []
    for name, hint in hints(cls).items():
        if dataclasses.is_dataclass(hint):
            path = f"{prefix}{name}"
            found.append((path, hint))
            found += _sections(hint, f"{path}.")
    return found


def _table(data: dict, path: str) -> dict:
    for part in path.split("."):
        data = data.setdefault(part, {})
    return data


def _typo(name: str) -> str:
    """Two neighbouring letters swapped: repetitions -> rpeetitions, offset_v -> offest_v."""
    k = next((k for k in range(1, len(name) - 1) if name[k] != name[k + 1]), None)
    return name + "x" if k is None else name[:k] + name[k + 1] + name[k] + name[k + 2:]


SECTION_FIELDS = [(section, f.name) for section, cls in _sections()
                  for f in dataclasses.fields(cls) if not dataclasses.is_dataclass(
                      hints(cls)[f.name])]


@pytest.mark.parametrize(("section", "name"), SECTION_FIELDS,
                         ids=[f"{s}.{n}" for s, n in SECTION_FIELDS])
def test_a_typo_of_any_key_in_any_section_names_the_key_it_meant(section, name):
    data = copy.deepcopy(BASE)
    table = _table(data, section)
    value = table.pop(name, None)
    table[_typo(name)] = value if value is not None else 1
    with pytest.raises(ConfigError) as err:
        setup_from_dict(data)
    assert err.value.field == f"{section}.{_typo(name)}"
    assert f"did you mean {name}?" in str(err.value)
    assert name in err.value.allowed


@pytest.mark.parametrize(("toml", "field", "text"), [
    ('[device]\nkind = "nidaqx"', "device.kind", "did you mean 'nidaq'?"),
    ("[session]\nrepetitons = 5", "session.repetitons", "did you mean repetitions?"),
    ('[grid]\nordr = "row-wise"', "grid.ordr", "did you mean order?"),
    ("[room]\nabsorbtion = 0.3", "room.absorbtion", "did you mean absorption?"),
    ('[session]\nnote = "x"', "session.note", "did you mean notes?"),
    ('[ranging.acquisition]\nai_rate_hz = "fast"', "ranging.acquisition.ai_rate_hz",
     "'fast' is not allowed: it must be a number"),
    ('[ranging.environment]\ntemperature_c = "20"', "ranging.environment.temperature_c",
     "'20' is not allowed: it must be a number"),
    ("[mock]\nnoise = 0.1", "mock.noise", "did you mean noise_v?"),
    ('[device]\nnmae = "Dev1"', "device.nmae", "did you mean name?"),
    ("[mock]\nrealtime = 1", "mock.realtime", "it must be true or false"),
    ("[session]\nrepetitions = 2.5", "session.repetitions", "it must be a whole number"),
    ("[device]\nai_range_v = 2.0", "device.ai_range_v", "+-10, +-5, +-1 or +-0.2 V"),
    ('[speaker]\ndirectivity = "tweter"', "speaker.directivity", "did you mean 'tweeter'?"),
    ('[grid]\norder = "zigzag"', "grid.order", "one of 'row-wise', 'serpentine'"),
    ("[mock]\nnoise_v = -0.1", "mock.noise_v", "zero or a positive number"),
    ("[room]\nsize_m = [6, -4, 3]", "room.size_m", "three positive lengths"),
    ("[ranging.acquisition]\nfront_end_band_hz = [25000.0]",
     "ranging.acquisition.front_end_band_hz", "a list of two numbers"),
    ("[rooom]\nsize_m = [6, 4, 3]", "rooom", "[rooom] is not a known section: did you mean room?"),
])
def test_the_observed_set_up_mistakes_are_one_sentence_each(toml, field, text):
    data = copy.deepcopy(BASE)
    for key, table in tomllib.loads(toml).items():
        if isinstance(table, dict) and key in data:
            for sub, value in table.items():
                if isinstance(value, dict):
                    data[key].setdefault(sub, {}).update(value)
                else:
                    data[key][sub] = value
        else:
            data[key] = table
    with pytest.raises(ConfigError) as err:
        setup_from_dict(data)
    message = str(err.value)
    assert err.value.field == field and text in message
    assert message.count(". ") == 0 and message.endswith(".")  # one sentence


def test_a_missing_required_key_says_what_to_give():
    data = copy.deepcopy(BASE)
    del data["speaker"]["position_m"]
    with pytest.raises(ConfigError, match=r"speaker.position_m is missing: it is required "
                                          r"\(a list of three numbers\)"):
        setup_from_dict(data)


def test_a_typo_in_the_device_kind_never_records_with_the_mock(tmp_path, capsys):
    config = tmp_path / "typo.toml"
    config.write_text(PAPER_ROOM.read_text().replace('kind = "mock"', 'kind = "nidaqx"'))
    session = tmp_path / "s.labapp"
    assert main(["record", "--config", str(config), "--out", str(session)]) == 2
    assert "device.kind = 'nidaqx' is not allowed" in capsys.readouterr().err
    assert not session.exists()


def test_repetitions_are_the_ones_written():
    """The paper-room file's own values arrive, none replaced by a default."""
    setup = load_setup(PAPER_ROOM)
    assert setup.repetitions == BASE["session"]["repetitions"] == 3
    assert setup.room.absorption == tuple(BASE["room"]["absorption"])
    assert setup.ranging.sound_speed_mps == pytest.approx(speed_of_sound_mps(20.0, 50.0))
    assert len(setup.grid.points) == 63


def test_a_stored_session_set_up_round_trips():
    setup = load_setup(PAPER_ROOM)
    assert setup_from_dict(setup.to_dict()) == setup


def test_the_choices_are_the_schema_literals():
    assert choices(SetupFile, "device.kind") == ["mock", "nidaq"]
    assert choices(SetupFile, "speaker.directivity") == ["omni", "quasi-omni", "tweeter"]
    assert choices(SetupFile, "ranging.chirp.f_start_hz") is None


_LEAVES = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
_VALUES = st.recursive(_LEAVES, lambda inner: st.lists(inner, max_size=4)
                       | st.dictionaries(st.text(max_size=6), inner, max_size=3), max_leaves=8)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(section=st.sampled_from([s for s, _ in _sections()]), key=st.text(max_size=12),
       value=_VALUES)
def test_any_value_anywhere_gives_a_set_up_or_one_sentence(section, key, value):
    data = copy.deepcopy(BASE)
    _table(data, section)[key] = value
    try:
        setup_from_dict(data)
    except UserError as exc:
        assert str(exc).endswith((".", ".)", "?")), str(exc)


@settings(max_examples=200, deadline=None)
@given(field=st.sampled_from(SECTION_FIELDS), value=_VALUES)
@example(field=("ranging.acquisition", "ao_rate_hz"), value=4.4e11)  # once a 98 GiB buffer
@example(field=("ranging.chirp", "duration_s"), value=2.3e8)  # once a 424 TiB buffer
@example(field=("ranging.timing", "wake_delay_s"), value=2.3e8)
def test_any_value_of_a_known_field_gives_a_set_up_or_one_sentence(field, value):
    section, name = field
    data = copy.deepcopy(BASE)
    _table(data, section)[name] = value
    try:
        setup_from_dict(data)
    except UserError as exc:
        assert getattr(exc, "field", None), str(exc)


@pytest.mark.parametrize(("line", "new", "field"), [
    ("ai_rate_hz = 196000.0", "ai_rate_hz = 1e7", "ranging.acquisition.ai_rate_hz"),
    ("ao_rate_hz = 250000.0", "ao_rate_hz = 5e6", "ranging.acquisition.ao_rate_hz"),
    ("amplitude_v = 2.5", "amplitude_v = 10.0", "ranging.chirp.amplitude_v"),
    ('pfi = "PFI0"', 'pfi = "PFI99"', "device.pfi"),
])
def test_what_the_device_cannot_do_is_refused_before_a_session_exists(line, new, field,
                                                                         tmp_path, capsys):
    config = tmp_path / "limits.toml"
    config.write_text(PAPER_ROOM.read_text().replace(line, new, 1))
    with pytest.raises(ConfigError) as err:
        load_setup(config)
    assert err.value.field == field and "is not supported by the device" in str(err.value)
    assert main(["record", "--mock", "--config", str(config), "--out",
                 str(tmp_path / "s.labapp")]) == 2
    assert capsys.readouterr().err.startswith(f"labapp: {field}: ")
    assert not (tmp_path / "s.labapp").exists()


@pytest.mark.parametrize("target", ["missing.csv", "."], ids=["missing", "a folder"])
def test_a_grid_csv_that_cannot_be_read_is_one_sentence(target, tmp_path):
    config = tmp_path / "csv.toml"
    text = PAPER_ROOM.read_text()
    start, end = text.index("x_m = ["), text.index('order = "serpentine"')
    config.write_text(text[:start] + f'csv = "{target}"\n' + text[end:])
    with pytest.raises(ConfigError, match=r"grid.csv = .* cannot be read") as err:
        load_setup(config)
    assert err.value.field == "grid.csv"


def test_a_set_up_that_is_not_utf8_is_one_sentence(tmp_path):
    config = tmp_path / "latin1.toml"
    config.write_bytes(b"\xff\xfe" + PAPER_ROOM.read_bytes())
    with pytest.raises(ConfigError, match="is not UTF-8 text"):
        load_setup(config)


def test_two_grid_forms_at_once_are_refused():
    data = copy.deepcopy(BASE)
    data["grid"].update(origin_m=[0.2, 0.31], pitch_m=0.3, columns=9, rows=7)
    with pytest.raises(ConfigError, match=r"\[grid\] gives x_m and y_m and also origin_m"):
        setup_from_dict(data)


def test_a_grid_without_its_height_says_so():
    data = copy.deepcopy(BASE)
    del data["grid"]["z_m"]
    with pytest.raises(ConfigError, match=r"grid\.z_m is missing") as err:
        setup_from_dict(data)
    assert err.value.field == "grid.z_m"
