import pytest

from labapp.config import (
    AcquisitionConfig,
    ChirpConfig,
    ConfigError,
    EnvironmentConfig,
    RangingConfig,
    TimingConfig,
)


def test_defaults_are_the_paper_system():
    cfg = RangingConfig()
    assert cfg.wake_delay_s == pytest.approx(0.029)
    assert cfg.window_samples == 196
    assert cfg.sound_speed_mps == pytest.approx(343.99, abs=0.01)  # 20 C, 50 % RH
    assert RangingConfig.paper().sound_speed_mps == 340.0


@pytest.mark.parametrize(
    ("build", "field", "value"),
    [
        (lambda: RangingConfig(chirp=ChirpConfig(f_start_hz=100e3)), "chirp.f_start_hz", "100000"),
        (lambda: RangingConfig(acquisition=AcquisitionConfig(ao_rate_hz=80e3)),
         "chirp.f_start_hz", "45000"),
        (lambda: RangingConfig(timing=TimingConfig(tau_rx_s=0.03)), "timing.tau_rx_s", "0.03"),
        (lambda: RangingConfig(timing=TimingConfig(tau_rx_s=30e-6)), "timing.tau_rx_s", "3e-05"),
        (lambda: TimingConfig(wake_delay_s=-0.001), "timing.wake_delay_s", "-0.001"),
        (lambda: ChirpConfig(duration_s=0.0), "chirp.duration_s", "0.0"),
        (lambda: ChirpConfig(f_stop_hz=45e3), "chirp.f_stop_hz", "45000"),
        (lambda: AcquisitionConfig(ai_rate_hz=-1.0), "acquisition.ai_rate_hz", "-1.0"),
        (lambda: AcquisitionConfig(adc_bits=0), "acquisition.adc_bits", "0"),
        (lambda: EnvironmentConfig(sound_speed_mps=1500.0), "environment.sound_speed_mps", "1500"),
        (lambda: EnvironmentConfig(relative_humidity_pct=120), "relative_humidity_pct", "120"),
    ],
)
def test_bad_values_name_field_value_and_what_is_allowed(build, field, value):
    with pytest.raises(ConfigError) as err:
        build()
    message = str(err.value)
    assert field in message and value in message and "allowed" in message
    assert message.count(".") >= 1 and "\n" not in message


def test_from_dict_round_trips_and_rejects_unknown_keys():
    cfg = RangingConfig(timing=TimingConfig(wake_delay_s=0.02))
    assert RangingConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match=r"chirp\.f_strat_hz is not a known setting"):
        RangingConfig.from_dict({"chirp": {"f_strat_hz": 1.0}})
    with pytest.raises(ConfigError, match="rooms is not a known setting"):
        RangingConfig.from_dict({"rooms": {}})


def test_a_climate_beyond_the_sound_speed_formula_is_one_sentence_naming_the_humidity():
    with pytest.raises(ConfigError, match=r"relative_humidity_pct = 100.0 is not allowed: at 60 C "
                                          r"it makes the water vapour's mole fraction 0\.198"):
        EnvironmentConfig(temperature_c=60.0, relative_humidity_pct=100.0)
    EnvironmentConfig(temperature_c=60.0, relative_humidity_pct=100.0, sound_speed_mps=366.0)
    with pytest.raises(ConfigError, match=r"co2_ppm = -1\.0 is not allowed"):
        EnvironmentConfig(co2_ppm=-1.0)
