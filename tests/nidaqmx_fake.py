"""A stand-in for the nidaqmx module whose every object is specced on nidaqmx's real classes.

create_autospec(Task) alone leaves task.timing, task.triggers.start_trigger, the channel
collections and the streams as unchecked MagicMocks; here each is specced (spec_set) on its
own nidaqmx class, so a misspelt attribute or method fails the test. The fake also records
the order in which tasks start and what was written, and lets a test make reads fail.
"""

from __future__ import annotations

from types import SimpleNamespace
from unittest.mock import create_autospec

import nidaqmx
import nidaqmx.constants
import nidaqmx.errors
import numpy as np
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


class FakeNidaqmx:
    """Module-like: Task, constants, errors, system, stream_readers, stream_writers."""

    constants = nidaqmx.constants
    errors = nidaqmx.errors

    def __init__(self, devices=(("Dev1", "USB-6212"),), timebase_hz=20e6, runtime=True,
                 read_error_code=None, fill=None):
        self.events: list[tuple[str, str]] = []
        self.tasks: dict[str, object] = {}
        self.written: list[tuple[str, object]] = []
        self.reads: list[int] = []
        self.read_error_code = read_error_code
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
        for method in ("start", "stop", "close", "control"):
            getattr(task, method).side_effect = (
                lambda *a, _m=method, **k: self.events.append((name, _m)))
        task.write.side_effect = lambda data, **k: self.written.append((name, data))
        task.__enter__.return_value = task
        self.tasks[name] = task
        return task

    def _reader(self, cls):
        reader = _spec(cls)

        def read(data, number_of_samples_per_channel=-1, timeout=10.0):
            self.reads.append(number_of_samples_per_channel)
            if self.read_error_code is not None:
                raise nidaqmx.errors.DaqError("fake failure", self.read_error_code)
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
