"""Where the shaders and assets are, from a source checkout or an installed wheel.

In the repository they sit beside the package (``shaders/``, ``assets/``); a wheel ships
them inside it (``viewer/shaders``, ``viewer/assets``, see pyproject.toml).
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def _find(name: str) -> Path:
    for candidate in (_PACKAGE / name, _PACKAGE.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"dynlight's {name}/ folder is missing (looked in {_PACKAGE} and {_PACKAGE.parent})")


def shader_dir() -> Path:
    return _find("shaders")


def asset_dir() -> Path:
    return _find("assets")
