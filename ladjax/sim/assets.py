"""Locate the MJCF models shipped with ladjax.

Installed from a wheel, the models live inside the package as ``ladjax/_mjcf`` (the wheel
force-includes the repository's ``sim/mjcf`` there). Running from a source checkout, they are
read from ``<repo>/sim/mjcf``. :func:`mjcf_dir` returns whichever exists, preferring the
packaged copy, and :func:`model_path` resolves one file by name.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "LADJAX_MJCF_DIR"
"""Environment variable that, when set, overrides where the MJCF models are read from."""


def _candidates() -> list[Path]:
    here = Path(__file__).resolve().parent  # .../ladjax/sim
    pkg = here.parent  # .../ladjax
    out = []
    if os.environ.get(ENV_VAR):
        out.append(Path(os.environ[ENV_VAR]))
    out.append(pkg / "_mjcf")  # installed wheel
    out.append(pkg.parent / "sim" / "mjcf")  # source checkout
    return out


def mjcf_dir() -> Path:
    """The folder holding the shipped MJCF models.

    Raises:
        FileNotFoundError: if neither the packaged ``ladjax/_mjcf`` nor a source checkout's
            ``sim/mjcf`` (nor ``$LADJAX_MJCF_DIR``) holds ``wheelchair.xml``.
    """
    tried = _candidates()
    for path in tried:
        if (path / "wheelchair.xml").is_file():
            return path
    raise FileNotFoundError(
        "ladjax MJCF models not found; looked in " + ", ".join(str(p) for p in tried)
    )


def model_path(name: str) -> Path:
    """Path of a shipped model file, e.g. ``model_path("course_fig3a.xml")``.

    ``name`` may omit the ``.xml`` suffix. Raises :class:`FileNotFoundError` listing the
    available models if there is no such file.
    """
    if not name.endswith(".xml"):
        name = name + ".xml"
    folder = mjcf_dir()
    path = folder / name
    if not path.is_file():
        have = sorted(p.name for p in folder.glob("*.xml"))
        raise FileNotFoundError(f"no model {name!r} in {folder}; available: {have}")
    return path


def available_models() -> list[str]:
    """Names (without ``.xml``) of the shipped model files."""
    return sorted(p.stem for p in mjcf_dir().glob("*.xml"))
