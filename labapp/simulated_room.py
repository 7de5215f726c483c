"""The simulated replica of a set-up's room: what the mock DAQ hears, and what replay's
prediction (--predict-alpha) simulates."""

from __future__ import annotations

import numpy as np

from labapp.acoustics import AcousticChannel, ChannelModel, ShoeboxRoom
from labapp.acoustics.microphone import RoomMicrophone
from labapp.acoustics.receivers import receiver
from labapp.acoustics.transducers import (
    BandPass,
    Directivity,
    Omni,
    PistonTweeter,
    QuasiOmni,
)
from labapp.acquisition import chirp_of
from labapp.setup import SessionSetup


def mock_room(setup: SessionSetup) -> RoomMicrophone:
    """The simulated replica of the set-up's room that the mock DAQ hears."""
    r = setup.ranging
    band = r.acquisition.front_end_band_hz
    model = ChannelModel.of(setup.mock.mode)
    if model.mode == "physical":
        model = ChannelModel("physical", False, True, BandPass(*band) if band else None)
    directivities: dict[str, Directivity] = {
        "omni": Omni(), "quasi-omni": QuasiOmni(), "tweeter": PistonTweeter(aim=setup.speaker.aim)}
    directivity = directivities[setup.speaker.directivity]
    channel = AcousticChannel(ShoeboxRoom(setup.room.size_m, setup.room.absorption),
                              np.asarray(setup.speaker.position_m), chirp_of(r), model,
                              r.environment, directivity)
    foreign = None if setup.mock.receiver == "model" else receiver(setup.mock.receiver)
    return RoomMicrophone(channel, r.chirp, noise_v=setup.mock.noise_v, seed=setup.mock.seed,
                          receiver=foreign)
