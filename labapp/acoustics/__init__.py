"""Room acoustics: image-source rooms, transducers, air absorption, noise, the channel."""

from labapp.acoustics.channel import AcousticChannel, ChannelModel, Mode
from labapp.acoustics.room import GeometryError, ShoeboxRoom, image_sources

__all__ = ["AcousticChannel", "ChannelModel", "GeometryError", "Mode", "ShoeboxRoom",
           "image_sources"]
