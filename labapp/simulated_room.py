"""The simulated replica of a set-up's room: what the mock DAQ hears, and what replay's
prediction (--predict-alpha) simulates."""

from __future__ import annotations

import time

import numpy as np

from labapp.acoustics import AcousticChannel, ChannelModel, ShoeboxRoom
from labapp.acoustics.microphone import RoomMicrophone
from labapp.acoustics.receivers import Receiver, receiver
from labapp.acoustics.transducers import (
    BandPass,
    Directivity,
    Omni,
    PistonTweeter,
    QuasiOmni,
)
from labapp.acquisition import chirp_of
from labapp.geometry import Speaker
from labapp.setup import SessionSetup


class SpeakerSwitch:
    """Several speakers in one simulated room, played in turn: the microphone hears the one
    select(k) chose (after the set-up's gap, waited only when the mock runs in real time)."""

    def __init__(self, rooms: list[RoomMicrophone], gap_s: float, realtime: bool) -> None:
        self.rooms, self.gap_s, self.realtime = rooms, gap_s, realtime
        self.current = 0

    def select(self, k: int) -> None:
        if self.realtime and k != self.current:
            time.sleep(self.gap_s)
        self.current = k

    def __call__(self, ao_volts: np.ndarray, ao_rate_hz: float, sample_times_s: np.ndarray,
                 receiver_xyz: tuple[float, float, float]) -> np.ndarray:
        return self.rooms[self.current](ao_volts, ao_rate_hz, sample_times_s, receiver_xyz)


def mock_room(setup: SessionSetup) -> RoomMicrophone | SpeakerSwitch:
    """The simulated replica of the set-up's room that the mock DAQ hears: one microphone,
    or a switch between one per speaker (the k-th noise seeded with seed + k)."""
    if len(setup.played) == 1:
        return _microphone(setup, setup.speaker, setup.mock.seed)
    return SpeakerSwitch([_microphone(setup, s, setup.mock.seed + k)
                          for k, s in enumerate(setup.played)], setup.speaker_gap_s,
                         setup.mock.realtime)


def _microphone(setup: SessionSetup, speaker: Speaker, seed: int) -> RoomMicrophone:
    r = setup.ranging
    band = r.acquisition.front_end_band_hz
    model = ChannelModel.of(setup.mock.mode)
    if model.mode == "physical":
        model = ChannelModel("physical", False, True, BandPass(*band) if band else None)
    directivities: dict[str, Directivity] = {
        "omni": Omni(), "quasi-omni": QuasiOmni(), "tweeter": PistonTweeter(aim=speaker.aim)}
    channel = AcousticChannel(ShoeboxRoom(setup.room.size_m, setup.room.absorption),
                              np.asarray(speaker.position_m), chirp_of(r), model,
                              r.environment, directivities[speaker.directivity])
    foreign: Receiver | None = None
    if setup.mock.receiver == "realistic":
        foreign = setup.mock.chain
    elif setup.mock.receiver != "model":
        foreign = receiver(setup.mock.receiver)
    return RoomMicrophone(channel, r.chirp, noise_v=setup.mock.noise_v, seed=seed,
                          receiver=foreign)
