"""A stand-in for the nidaqmx module whose every object is specced on nidaqmx's real classes.

create_autospec(Task) alone leaves task.timing, task.triggers.start_trigger, the channel
collections and the streams as unchecked MagicMocks; here each is specced (spec_set) on its
own nidaqmx class, so a misspelt attribute or method fails the test. The fake also records
the order in which tasks start and what was written, and lets a test make reads or task calls
fail the way nidaqmx does: with a real nidaqmx.errors.DaqReadError (reads) or DaqError (task
calls) built from a nidaqmx.error_codes.DAQmxErrors member, so .error_code and .error_type are
the real ones.
"""

from __future__ import annotations

from types import SimpleNamespace
from unittest.mock import create_autospec

import nidaqmx
import nidaqmx.constants
import nidaqmx.error_codes
import nidaqmx.errors
import numpy as np
from nidaqmx.error_codes import DAQmxErrors
from nidaqmx.stream_readers import AnalogMultiChannelReader, AnalogSingleChannelReader
from nidaqmx.stream_writers import AnalogMultiChannelWriter
from nidaqmx.task import ExportSignals, InStream, OutStream, Task, Timing
from nidaqmx.task.collections import (
    AIChannelCollection,
    AOChannelCollection,
    COChannelCollection,
)
from nidaqmx.task.triggering import StartTrigger, Triggers


def _spec(cls):
    return create_autospec(cls, instance=True, spec_set=True)


def daq_error(error, task_name="", samps_per_chan_read=None):
    """The exception nidaqmx raises for a DAQmx error (a DAQmxErrors member, not an int).

    Reads raise DaqReadError carrying the samples read so far, everything else DaqError,
    as nidaqmx's library interpreter does (check_for_error).
    """
    if not isinstance(error, DAQmxErrors):
        raise TypeError(f"give a nidaqmx.error_codes.DAQmxErrors member, not {error!r}")
    message = f"{error.name.replace('_', ' ').capitalize()} (simulated DAQmx error)."
    if task_name:
        message += f"\n\nTask Name: {task_name}"
    if samps_per_chan_read is not None:
        return nidaqmx.errors.DaqReadError(message, error.value, samps_per_chan_read)
    return nidaqmx.errors.DaqError(message, error.value)


class FakeNidaqmx:
    """Module-like: Task, constants, errors, system, stream_readers, stream_writers."""

    constants = nidaqmx.constants
    errors = nidaqmx.errors
    error_codes = nidaqmx.error_codes

    def __init__(self, devices=(("Dev1", "USB-6212"),), timebase_hz=20e6, runtime=True,
                 read_error=None, fill=None, fail=None):
        """read_error: a DAQmxErrors member every read raises; fail: {(task name, method):
        DAQmxErrors member} for Task.start/stop/close/control/write to raise."""
        self.events: list[tuple[str, str]] = []
        self.tasks: dict[str, object] = {}
        self.written: list[tuple[str, object]] = []
        self.reads: list[int] = []
        self.read_error = read_error
        self.fail = dict(fail or {})
        self.fill = fill
        self.timebase_hz = timebase_hz
        self.runtime = runtime
        listed = [SimpleNamespace(name=n, product_type=p) for n, p in devices]

        def local():
            if not self.runtime:
                raise nidaqmx.errors.DaqNotFoundError("Could not find an installation of "
                                                      "NI-DAQmx.")
            return SimpleNamespace(devices=listed)

        self.system = SimpleNamespace(System=SimpleNamespace(local=local))
        self.stream_readers = SimpleNamespace(
            AnalogSingleChannelReader=lambda stream: self._reader(AnalogSingleChannelReader),
            AnalogMultiChannelReader=lambda stream: self._reader(AnalogMultiChannelReader))
        self.stream_writers = SimpleNamespace(AnalogMultiChannelWriter=self._writer)

    def Task(self, new_task_name=""):
        if not self.runtime:
            raise nidaqmx.errors.DaqNotFoundError("Could not find an installation of NI-DAQmx.")
        name = new_task_name
        task = _spec(Task)
        task.timing = _spec(Timing)
        task.triggers = _spec(Triggers)
        task.triggers.start_trigger = _spec(StartTrigger)
        task.ai_channels = _spec(AIChannelCollection)
        task.ao_channels = _spec(AOChannelCollection)
        task.co_channels = _spec(COChannelCollection)
        task.in_stream = _spec(InStream)
        task.out_stream = _spec(OutStream)
        task.export_signals = _spec(ExportSignals)

        def clock(rate, **kwargs):
            task.timing.samp_clk_rate = self.timebase_hz / np.floor(self.timebase_hz / rate
                                                                    + 1e-9)

        task.timing.cfg_samp_clk_timing.side_effect = clock

        def call(method):
            def side_effect(*args, **kwargs):
                self.events.append((name, method))
                if (name, method) in self.fail:
                    raise daq_error(self.fail[(name, method)], task_name=name)
            return side_effect

        for method in ("start", "stop", "close", "control"):
            getattr(task, method).side_effect = call(method)
        def write(data, **kwargs):
            if (name, "write") in self.fail:
                raise daq_error(self.fail[(name, "write")], task_name=name)
            self.written.append((name, data))

        task.write.side_effect = write
        task.__enter__.return_value = task
        self.tasks[name] = task
        return task

    def _reader(self, cls):
        reader = _spec(cls)

        def read(data, number_of_samples_per_channel=-1, timeout=10.0):
            self.reads.append(number_of_samples_per_channel)
            if self.read_error is not None:
                raise daq_error(self.read_error, task_name="labapp-ai", samps_per_chan_read=0)
            if self.fill is not None:
                data[...] = self.fill(data.shape)
            return number_of_samples_per_channel

        reader.read_many_sample.side_effect = read
        return reader

    def _writer(self, stream, auto_start=False):
        writer = _spec(AnalogMultiChannelWriter)
        writer.write_many_sample.side_effect = (
            lambda data, timeout=10.0: self.written.append(("ao-buffer", np.array(data))))
        return writer
