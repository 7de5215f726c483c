"""The nidaqmx backend's calls, checked against nidaqmx's real classes (through the fake)."""

from dataclasses import replace

import pytest
from nidaqmx.constants import AcquisitionType, DigitalWidthUnits, Edge, TaskMode
from nidaqmx.constants import TerminalConfiguration as Terminal
from nidaqmx_fake import FakeNidaqmx

from drivers.base import AcquisitionError, DriverNotInstalledError, UnsupportedSettingError
from drivers.nidaq import NidaqDriver, list_devices
from labapp.acquisition import measurement_config
from labapp.config import RangingConfig


def configured(trigger="cable", **change):
    fake = FakeNidaqmx(devices=(("Dev1", "USB-6212"), ("Dev2", "USB-6212")))
    driver = NidaqDriver(fake)
    config = replace(measurement_config(RangingConfig(), "Dev1", trigger=trigger), **change)
    driver.configure(config)
    return fake, driver, config


def test_cable_wiring_configures_ai_on_the_pfi_edge():
    fake, _driver, config = configured("cable")
    ai = fake.tasks["labapp-ai"]
    ai.ai_channels.add_ai_voltage_chan.assert_called_once_with(
        "Dev1/ai0", terminal_config=Terminal.RSE, min_val=-1.0, max_val=1.0)
    ai.timing.cfg_samp_clk_timing.assert_called_once_with(
        196_000.0, sample_mode=AcquisitionType.FINITE, samps_per_chan=196)
    ai.triggers.start_trigger.cfg_dig_edge_start_trig.assert_called_once_with(
        "/Dev1/PFI0", trigger_edge=Edge.RISING)
    ao = fake.tasks["labapp-ao"]
    ao.ao_channels.add_ao_voltage_chan.assert_called_once_with("Dev1/ao0:1", min_val=-10.0,
                                                               max_val=10.0)
    ao.timing.cfg_samp_clk_timing.assert_called_once_with(
        250_000.0, sample_mode=AcquisitionType.FINITE, samps_per_chan=config.ao_volts.shape[1])
    (buffer,) = [d for name, d in fake.written if name == "ao-buffer"]
    assert buffer.shape == config.ao_volts.shape and buffer.flags.c_contiguous
    for task in (ai, ao):
        task.control.assert_called_once_with(TaskMode.TASK_COMMIT)
    assert "labapp-co" not in fake.tasks


def test_counter_wiring_starts_ctr0_from_the_ao_start_trigger():
    fake, _driver, _config = configured("counter")
    co = fake.tasks["labapp-co"]
    co.co_channels.add_co_pulse_chan_time.assert_called_once_with(
        "Dev1/ctr0", initial_delay=pytest.approx(0.029), low_time=1e-6, high_time=1e-6)
    co.triggers.start_trigger.cfg_dig_edge_start_trig.assert_called_once_with(
        "/Dev1/ao/StartTrigger")
    fake.tasks["labapp-ai"].triggers.start_trigger.cfg_dig_edge_start_trig.assert_called_once_with(
        "/Dev1/Ctr0InternalOutput", trigger_edge=Edge.RISING)
    co.control.assert_called_once_with(TaskMode.TASK_COMMIT)


def test_internal_wiring_delays_the_ai_start_trigger():
    fake, _driver, _config = configured("internal")
    start = fake.tasks["labapp-ai"].triggers.start_trigger
    start.cfg_dig_edge_start_trig.assert_called_once_with("/Dev1/ao/StartTrigger",
                                                          trigger_edge=Edge.RISING)
    assert start.delay_units == DigitalWidthUnits.SECONDS
    assert start.delay == pytest.approx(0.029)


@pytest.mark.parametrize("trigger", ["cable", "counter", "internal"])
def test_the_receiver_starts_before_ao_and_reads_an_explicit_count(trigger):
    fake, driver, _config = configured(trigger)
    fake.events.clear()
    driver.capture()
    starts = [name for name, what in fake.events if what == "start"]
    expected = ["labapp-ai", "labapp-co", "labapp-ao"] if trigger == "counter" else [
        "labapp-ai", "labapp-ao"]
    assert starts == expected
    assert fake.reads == [196]
    fake.tasks["labapp-ao"].wait_until_done.assert_called_once_with(timeout=2.0)


def test_two_devices_transmit_on_one_and_receive_on_the_other():
    fake, _driver, _config = configured("cable", rx_device="Dev2")
    fake.tasks["labapp-ai"].ai_channels.add_ai_voltage_chan.assert_called_once_with(
        "Dev2/ai0", terminal_config=Terminal.RSE, min_val=-1.0, max_val=1.0)
    fake.tasks["labapp-ai"].triggers.start_trigger.cfg_dig_edge_start_trig.assert_called_once_with(
        "/Dev2/PFI0", trigger_edge=Edge.RISING)
    fake.tasks["labapp-ao"].ao_channels.add_ao_voltage_chan.assert_called_once_with(
        "Dev1/ao0:1", min_val=-10.0, max_val=10.0)


def test_loopback_reads_both_channels():
    fake, driver, _config = configured("cable", loopback_channel="ai1")
    ai = fake.tasks["labapp-ai"]
    assert [c.args[0] for c in ai.ai_channels.add_ai_voltage_chan.call_args_list] == [
        "Dev1/ai0", "Dev1/ai1"]
    record = driver.capture()
    assert record.loopback_v is not None and record.loopback_v.shape == (196,)


def test_a_short_read_is_not_stored():
    _fake, driver, _config = configured()
    reader = driver._reader
    reader.read_many_sample.side_effect = lambda data, **kw: 100
    with pytest.raises(AcquisitionError, match="returned 100 of 196 samples"):
        driver.capture()


def test_overflow_is_mapped():
    fake, driver, _config = configured()
    fake.read_error_code = -200361
    with pytest.raises(AcquisitionError, match="over- or underflow"):
        driver.capture()


def test_missing_runtime_is_one_sentence():
    fake = FakeNidaqmx(runtime=False)
    with pytest.raises(DriverNotInstalledError, match="NI-DAQmx runtime is not installed"):
        list_devices(fake)
    with pytest.raises(DriverNotInstalledError):
        NidaqDriver(fake).configure(measurement_config(RangingConfig(), "Dev1"))


def test_a_different_product_is_refused():
    fake = FakeNidaqmx(devices=(("Dev1", "USB-6001"),))
    with pytest.raises(UnsupportedSettingError, match="set up for the USB-6212"):
        NidaqDriver(fake).configure(measurement_config(RangingConfig(), "Dev1"))


def test_discovery_lists_devices():
    fake = FakeNidaqmx(devices=(("Dev1", "USB-6212"), ("Dev3", "USB-6211")))
    assert list_devices(fake) == [("Dev1", "USB-6212"), ("Dev3", "USB-6211")]


def test_real_runtime_absence_is_reported_on_this_machine():
    try:
        devices = list_devices()
    except DriverNotInstalledError as exc:
        assert "not installed" in str(exc)
    else:
        assert isinstance(devices, list)
