"""Package data the commands need at run time (read through labapp.defaults): the default
set-up, paper-room.toml, of which sessions/paper-room.toml is a copy for reading and editing."""
