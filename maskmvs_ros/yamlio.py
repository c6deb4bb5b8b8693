"""Reading YAML mappings safely (``yaml.safe_load``; nothing is unpickled)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml

from maskmvs_ros.errors import ConfigError

__all__ = ["load_yaml"]


def load_yaml(path: str | os.PathLike[str], what: str = "config") -> dict[str, Any]:
    """Read a YAML file whose top level is a mapping (empty file: ``{}``).

    ``what`` names the file's role in error messages (``config``, ``planes file``).
    """
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as err:
        raise ConfigError(f"{what} {str(p)!r}: cannot read: {err.strerror}") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"{what} {str(p)!r}: not valid YAML: {err}") from err
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {str(p)!r}: expected a mapping at the top level, got {type(data).__name__}")
    return data
