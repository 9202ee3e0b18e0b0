"""YAML reading and writing shared by the parameter, randomization and sysid files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml


def looks_like_path(source: str | Path) -> bool:
    """True for a Path, or a one-line string naming a .yaml/.yml file or an existing file."""
    if isinstance(source, Path):
        return True
    return "\n" not in source and (source.endswith((".yaml", ".yml")) or Path(source).is_file())


def dump_yaml(data: dict[str, Any], path: str | Path | None = None) -> str:
    """YAML text of `data` in its own key order (floats by repr: they load back exactly); written to `path` if given."""
    text = yaml.safe_dump(data, sort_keys=False)
    if path is not None:
        Path(path).write_text(text)
    return text


def load_yaml(source: str | Path, what: str) -> Any:
    """Parse a YAML file path or YAML text; a parse error is a ValueError naming `what`."""
    text = Path(source).read_text() if looks_like_path(source) else str(source)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"{what} YAML does not parse: {exc}") from None
