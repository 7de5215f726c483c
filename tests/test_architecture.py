"""docs/architecture.md's table of layers is the contract `lint-imports` checks
(pyproject.toml): the same rows, in the same order, naming the same modules."""

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def contract_layers() -> list[set[str]]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    (layers,) = [c for c in config["tool"]["importlinter"]["contracts"] if c["type"] == "layers"]
    assert layers["containers"] == ["labapp"] and layers["exhaustive"] is True
    return [{name.strip() for name in re.split(r"[|:]", row)} for row in layers["layers"]]


def table_layers() -> list[set[str]]:
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    rows = [line for line in text.splitlines() if line.startswith("| ")][2:]  # head, rule
    modules = [line.split(" | ")[1] for line in rows if not line.startswith("| drivers |")]
    return [set(re.findall(r"`labapp\.([a-z_]+)", cell)) for cell in modules]


def test_the_architecture_table_is_the_layers_contract():
    assert table_layers() == contract_layers()
