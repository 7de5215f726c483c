"""Where the built-in defaults live: package data (labapp/data/), found through
importlib.resources, so an installed wheel has them as a source checkout does.

Nothing here is looked up beside the source tree: `sessions/paper-room.toml` is a copy for
users to read (or to copy, edit and pass with --config); tests/test_packaging.py checks
that it is identical to labapp/data/paper-room.toml.
"""

from __future__ import annotations

import atexit
import functools
import json
from contextlib import ExitStack
from importlib.resources import as_file, files
from pathlib import Path

DATA_PACKAGE = "labapp.data"
DEFAULT_CONFIG_NAME = "paper-room.toml"

_files = ExitStack()
atexit.register(_files.close)


def data_file(name: str) -> Path:
    """A file of labapp/data/ as a real path, for as long as the process runs (installed as
    files it is the file itself; from a zip it is extracted once and removed at exit)."""
    return _files.enter_context(as_file(files(DATA_PACKAGE).joinpath(name)))


# The paper's set-up: `labapp record` without --config, the GUI's first start, `bench --sessions`.
DEFAULT_CONFIG: Path = data_file(DEFAULT_CONFIG_NAME)
DEFAULT_REPLAY_OUT = Path("out")  # replay's tables and figures, relative to the current folder


@functools.cache
def source_checkout() -> Path | None:
    """The folder labapp was installed from, when pip recorded a local one (`pip install -e
    .` or `pip install .` in a checkout): where README.md and docs/ are, which no wheel
    carries. None for a wheel from an index, or a folder that is gone."""
    from importlib.metadata import distributions
    from urllib.parse import unquote, urlparse

    # every record of labapp on the path (a checkout's own labapp.egg-info holds no
    # direct_url.json; the installed dist-info does)
    for dist in distributions(name="labapp"):
        record = dist.read_text("direct_url.json")
        url = urlparse(json.loads(record).get("url", "")) if record else None
        if url is not None and url.scheme == "file":
            folder = Path(unquote(url.path))
            return folder if (folder / "README.md").is_file() else None
    return None
