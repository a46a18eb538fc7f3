"""Reading YAML the one safe way, with errors that name the file and line.

PyYAML is imported by the functions, not the module: the command line's modules import
this one, and `punctures --help` reads no YAML.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from punctures.errors import InvalidInput


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file with the safe loader; a missing or malformed file is `InvalidInput`."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InvalidInput(str(p), "file not found") from None
    except UnicodeDecodeError:
        raise InvalidInput(str(p), "not a UTF-8 text file; give a YAML file") from None
    except OSError as err:
        raise InvalidInput(str(p), f"cannot read: {err.strerror}") from None
    import yaml

    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(err, "problem", None) or "invalid YAML"
        raise InvalidInput(str(p), f"{problem}{where}") from None


def dump_yaml(data: Any) -> str:
    """YAML text with keys in the given order, for files people read and diff."""
    import yaml

    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
